//! A box that holds the image of a box: where a deformed object can be, so
//! that it is culled from the views it cannot reach without deforming its
//! hull to find out. Each layer's bound holds for every point of the box
//! (docs/method.md, "Bounds of a deformed box"); none is tight, all are cheap
//! enough to take at every pose.

use glam::{DAffine3, DVec3};

use super::kelvinlet::{Kelvinlet, KelvinletBrush};
use super::lbs::LinearBlendSkin;
use super::warp::{BendWarp, TwistWarp};
use super::{DeformStack, Deformer, FfdLattice};
use crate::math::{Aabb, frobenius};

impl DeformStack {
    /// A box holding `D(x)` for every `x` in `rest`: each layer's bound in
    /// turn. [`Aabb::EVERYTHING`] where a bound is not finite (a layer's
    /// parameters out of range), so nothing that uses it culls wrongly.
    pub fn image_bound(&self, rest: &Aabb) -> Aabb {
        self.layers.iter().fold(*rest, |b, layer| layer.image_bound(&b))
    }
}

impl Deformer {
    /// A box holding this layer's image of every point of `b`; empty for an
    /// empty `b`, [`Aabb::EVERYTHING`] where `b` or the bound is not finite.
    pub fn image_bound(&self, b: &Aabb) -> Aabb {
        if b.is_empty() {
            return Aabb::EMPTY;
        }
        if !b.is_bounded() {
            return Aabb::EVERYTHING;
        }
        let bound = match self {
            Deformer::Affine(m) => affine_image(m, b),
            Deformer::Skin(skin) => skin_image(skin, b),
            Deformer::Kelvinlet(k) => b.expanded(kelvinlet_reach(k)),
            Deformer::Lattice(l) => lattice_image(l, b),
            Deformer::Twist(t) => twist_image(t, b),
            Deformer::Bend(w) => bend_image(w, b),
        };
        if bound.is_bounded() { bound } else { Aabb::EVERYTHING }
    }
}

/// The box of the box's image: its centre mapped, its half extents through
/// the linear part's magnitudes (exact, and one product for eight corners).
fn affine_image(m: &DAffine3, b: &Aabb) -> Aabb {
    let (centre, half) = (m.transform_point3(b.center()), (b.max - b.min) * 0.5);
    let a = m.matrix3;
    let reach = a.x_axis.abs() * half.x + a.y_axis.abs() * half.y + a.z_axis.abs() * half.z;
    Aabb { min: centre - reach, max: centre + reach }
}

/// Linear blend skinning moves each point to a convex combination of its
/// joints' images of it (the weights are non-negative and sum to one, for
/// bone weights and a volume's alike), so into the box of every joint's
/// image of the box.
fn skin_image(skin: &LinearBlendSkin, b: &Aabb) -> Aabb {
    skin.joints.iter().fold(Aabb::EMPTY, |acc, j| acc.union(&affine_image(&j.matrix, b)))
}

/// The most a Kelvinlet brush moves any point: each term's displacement,
/// a sum of powers of `r` over powers of `r_ε`, is bounded over all of
/// space by the sum of those parts' largest values (docs/method.md, "Bounds
/// of a deformed box"), and a brush in steps moves each step by its share
/// of that.
fn kelvinlet_reach(k: &Kelvinlet) -> f64 {
    // With t = r/ε, the largest values of t/(1 + t²)^{3/2}, t/(1 + t²)^{5/2}
    // and t³/(1 + t²)^{5/2} (at t = 1/√2, 1/2 and √1.5), rounded up.
    const R_3: f64 = 0.3850;
    const R_5: f64 = 0.2863;
    const R3_5: f64 = 0.1860;
    let b = k.gpu_b();
    // Per unit raw parameter, times 1/ε (grab) or 1/ε² (the others). A
    // grab's `(1 − b)/r_ε + e²/(2r_ε³) + b r²/r_ε³` is largest at its centre.
    let (size, per_eps, power) = match &k.brush {
        KelvinletBrush::Grab { displacement } => (displacement.length(), 1.5 - b, 1),
        KelvinletBrush::Twist { rotation } => (rotation.length(), R_3 + 1.5 * R_5, 2),
        KelvinletBrush::Scale { rate } => (rate.abs() * (2.0 * b - 1.0).abs(), R_3 + 1.5 * R_5, 2),
        KelvinletBrush::Pinch { strain } => {
            (frobenius(strain), (2.0 * b - 1.0).abs() * R_3 + 1.5 * R_5 + 3.0 * b * R3_5, 2)
        }
    };
    let terms: f64 = k.gpu_terms().iter().map(|&(eps, w)| w.abs() * per_eps / eps.powi(power)).sum();
    size * terms / k.gpu_normalisation().abs()
}

/// `D = x + Σ aᵢ(x) bⱼ(y) cₖ(z) dᵢⱼₖ` is multilinear in the three axes'
/// weight vectors, so over a part of the box where each axis's weights stay
/// in a polytope, `D − x` stays in the box of its values at the polytopes'
/// vertices. Inside the lattice's box an axis's Bernstein weights lie in the
/// simplex of the unit vectors; beyond a face they continue along the
/// tangent, linear in the distance beyond, so between their values at the
/// part's two ends. The box is cut into its parts below, inside and above
/// the lattice on each axis, and each part bounded so.
fn lattice_image(l: &FfdLattice, b: &Aabb) -> Aabb {
    let size = l.max - l.min;
    let (lo, hi) = ((b.min - l.min) / size, (b.max - l.min) / size);
    let parts: [Vec<AxisPart>; 3] = std::array::from_fn(|a| axis_parts(lo[a], hi[a], l.resolution[a] as usize));
    // Inside on every axis the vertices' values are the displacements themselves.
    let all_moves = Aabb::from_points(l.displacements.iter().copied());
    let mut image = Aabb::EMPTY;
    for px in &parts[0] {
        for py in &parts[1] {
            for pz in &parts[2] {
                let moves = if px.inside && py.inside && pz.inside { all_moves } else { part_moves(l, [px, py, pz]) };
                let (from, to) = (DVec3::new(px.from, py.from, pz.from), DVec3::new(px.to, py.to, pz.to));
                let part = Aabb { min: l.min + size * from, max: l.min + size * to };
                image = image.union(&Aabb { min: part.min + moves.min, max: part.max + moves.max });
            }
        }
    }
    image
}

/// The box of `D − x` at every combination of the parts' weight vertices.
fn part_moves(l: &FfdLattice, [px, py, pz]: [&AxisPart; 3]) -> Aabb {
    let mut moves = Aabb::EMPTY;
    for wz in &pz.weights {
        for wy in &py.weights {
            for wx in &px.weights {
                let mut u = DVec3::ZERO;
                for &(k, c) in wz {
                    for &(j, bj) in wy {
                        for &(i, ai) in wx {
                            let d = l.displacements[l.index(glam::UVec3::new(i as u32, j as u32, k as u32))];
                            u += d * (ai * bj * c);
                        }
                    }
                }
                moves = moves.union(&Aabb { min: u, max: u });
            }
        }
    }
    moves
}

/// One axis's stretch of a box, in the lattice's unit coordinates, and the
/// vertices of the polytope its basis weights stay in there (sparse:
/// `(control index, weight)`).
struct AxisPart {
    from: f64,
    to: f64,
    /// Inside the lattice's box: the weights are the unit vectors.
    inside: bool,
    weights: Vec<Vec<(usize, f64)>>,
}

/// The parts of `[lo, hi]` below 0, in `[0, 1]` and above 1 for `n` control
/// points: inside, the unit weight vectors; beyond a face, the tangent's
/// weights at the part's two ends.
fn axis_parts(lo: f64, hi: f64, n: usize) -> Vec<AxisPart> {
    let m = (n - 1) as f64;
    let below = |t: f64| vec![(0, 1.0 - m * t), (1, m * t)];
    let above = |t: f64| vec![(n - 1, 1.0 + m * (t - 1.0)), (n - 2, -m * (t - 1.0))];
    let mut parts = Vec::new();
    if lo < 0.0 {
        let to = hi.min(0.0);
        parts.push(AxisPart { from: lo, to, inside: false, weights: vec![below(lo), below(to)] });
    }
    if lo <= 1.0 && hi >= 0.0 {
        let weights = (0..n).map(|i| vec![(i, 1.0)]).collect();
        parts.push(AxisPart { from: lo.max(0.0), to: hi.min(1.0), inside: true, weights });
    }
    if hi > 1.0 {
        let from = lo.max(1.0);
        parts.push(AxisPart { from, to: hi, inside: false, weights: vec![above(from), above(hi)] });
    }
    parts
}

/// The box around the piece of the cylinder about `axis` through `origin`
/// with `radius` between `from` and `to` along it.
fn cylinder_box(origin: DVec3, axis: DVec3, (from, to): (f64, f64), radius: f64) -> Aabb {
    let across = (DVec3::ONE - axis * axis).max(DVec3::ZERO).map(f64::sqrt) * radius;
    let (p, q) = (origin + axis * from, origin + axis * to);
    Aabb { min: p.min(q) - across, max: p.max(q) + across }
}

/// A twist turns each point about the axis: its distance from the axis and
/// its place along it stay, so the box goes into the cylinder through its
/// corners (the distance from a line is convex: largest at a corner).
fn twist_image(t: &TwistWarp, b: &Aabb) -> Aabb {
    let a = t.axis.normalize();
    let (along, radius) = corner_reach(b, t.origin, a, |l| (l - a * l.dot(a)).length());
    cylinder_box(t.origin, a, along, radius)
}

/// A bend keeps each point's coordinate across the bend plane, and in the
/// plane moves it no farther from the origin than the bent length plus its
/// offset from the line: `|(X, Y)| ≤ |x| + |y|` in the bend's frame (its
/// arc's chord is no longer than the arc, the rest turns rigidly).
fn bend_image(w: &BendWarp, b: &Aabb) -> Aabb {
    let e = w.frame();
    let across = e.z_axis;
    let (along, radius) = corner_reach(b, w.origin, across, |l| l.dot(e.x_axis).abs() + l.dot(e.y_axis).abs());
    cylinder_box(w.origin, across, along, radius)
}

/// Over `b`'s corners, relative to `origin`: the range of their coordinate
/// along `axis`, and the largest `reach` (a convex function, so its largest
/// over the box is at a corner).
fn corner_reach(b: &Aabb, origin: DVec3, axis: DVec3, reach: impl Fn(DVec3) -> f64) -> ((f64, f64), f64) {
    b.corners().iter().fold(((f64::INFINITY, f64::NEG_INFINITY), 0.0f64), |((lo, hi), r), c| {
        let l = *c - origin;
        let t = l.dot(axis);
        ((lo.min(t), hi.max(t)), r.max(reach(l)))
    })
}

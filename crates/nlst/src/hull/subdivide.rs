//! Deforming the hull and subdividing it where the deformation bends.

use std::collections::HashMap;

use glam::DVec3;
use rayon::prelude::*;

use super::bvh::HullBvh;
use super::{HullSettings, RestHull};
use crate::deform::{DEFAULT_FOLD_DET, DeformStack, Deformation, Deformer, is_folded};
use crate::math::{Aabb, singular_values};

/// What subdivision did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SubdivisionStats {
    /// Rounds that split at least one edge.
    pub levels: u32,
    /// Edges split in all rounds.
    pub split_edges: usize,
    /// Whether `max_triangles` stopped it early.
    pub truncated: bool,
    /// The largest linearisation error left, relative to its edge's threshold
    /// (≤ 1 when every edge is fine enough).
    pub worst_error_ratio: f64,
    /// Triangles dropped because the deformation sent a vertex to NaN or
    /// infinity (an invalid deformer): the object is incomplete, not broken.
    pub dropped_triangles: usize,
}

/// Which poses a hull's triangles are chosen for ([`DeformedHull::on_fewest`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChosenFor {
    /// The pose they are built at, which the object keeps (a settled object).
    ThisPose,
    /// Any pose of the same layers, to which the GPU deforms them
    /// ([`DeformedHull::redeform`]): an animated object.
    AnyPose,
}

/// The hull deformed into world space: rest and world positions per vertex, the
/// same triangles, and a BVH over the world triangles.
#[derive(Clone)]
pub struct DeformedHull {
    /// Rest-space positions (the start guesses rays interpolate).
    pub rest: Vec<DVec3>,
    /// `D(rest)`.
    pub world: Vec<DVec3>,
    /// Triangles, outward-oriented.
    pub triangles: Vec<[u32; 3]>,
    /// The rest hull's margin `δ`.
    pub margin: f64,
    /// What subdivision did.
    pub stats: SubdivisionStats,
    pub(super) bvh: HullBvh,
    pub(super) bounds: Aabb,
}

impl std::fmt::Debug for DeformedHull {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DeformedHull")
            .field("vertices", &self.world.len())
            .field("triangles", &self.triangles.len())
            .field("margin", &self.margin)
            .field("bounds", &self.bounds)
            .finish_non_exhaustive()
    }
}

/// Rounds of adaptive subdivision: [`HullSettings::max_levels`] counts
/// halvings from the meshed hull's edges (about a cell), so a decimated
/// hull's longer edges get the rounds that bring them down to a cell on top.
fn adaptive_rounds(hull: &RestHull, settings: &HullSettings) -> u32 {
    let longest = hull
        .triangles
        .iter()
        .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
        .map(|(a, b)| hull.positions[a as usize].distance(hull.positions[b as usize]))
        .fold(0.0, f64::max);
    let cell = hull.cell_size;
    let coarse = if longest > 2.0 * cell { (longest / cell).log2().ceil().min(16.0) as u32 } else { 0 };
    settings.max_levels.min(super::MAX_HULL_LEVELS) + coarse
}

/// Interpolation points along an edge for its linearisation error.
const EDGE_SAMPLES: [f64; 3] = [0.25, 0.5, 0.75];

/// `max_λ |D(lerp(a, b, λ)) − lerp(D(a), D(b), λ)|` over [`EDGE_SAMPLES`], and the
/// edge's threshold `error_fraction·δ·σ_min(J(midpoint))`.
fn edge_error(
    d: &(impl Deformation + Sync),
    ra: DVec3,
    rb: DVec3,
    wa: DVec3,
    wb: DVec3,
    margin: f64,
    fraction: f64,
) -> (f64, f64) {
    let mut err: f64 = 0.0;
    let mut threshold = 0.0;
    for &l in &EDGE_SAMPLES {
        let (p, j) = d.apply_with_jacobian(ra.lerp(rb, l));
        err = err.max((p - wa.lerp(wb, l)).length());
        if l == 0.5 {
            threshold = fraction * margin * singular_values(&j)[2];
        }
    }
    (err, threshold)
}

impl DeformedHull {
    /// Deforms `hull` by `d`, subdividing adaptively per `settings`.
    pub fn new(hull: &RestHull, d: &(impl Deformation + Sync), settings: &HullSettings) -> Self {
        Self::refine(hull, d, settings, adaptive_rounds(hull, settings), f64::INFINITY, |e, t| e > t)
    }

    /// Like [`Self::new`], for triangles that will be deformed to other poses
    /// ([`Self::redeform`]): every rest edge longer than
    /// [`HullSettings::max_edge_cells`] cells is split as well, whatever this
    /// pose does to it. A long flat triangle that this pose leaves flat (a
    /// decimated face) would bend at another, and its linearisation error
    /// grows with the square of its length.
    pub fn capped(hull: &RestHull, d: &(impl Deformation + Sync), settings: &HullSettings) -> Self {
        let cap = settings.max_edge_cells * hull.cell_size;
        let max_edge = if cap > 0.0 { cap } else { f64::INFINITY };
        Self::refine(hull, d, settings, adaptive_rounds(hull, settings), max_edge, |e, t| e > t)
    }

    /// The fewest triangles that hold `stack`: those of `decimated`
    /// ([`RestHull::simplified`] of `meshed`) subdivided where `stack` bends
    /// (and, for [`ChosenFor::AnyPose`], where an edge is long:
    /// [`Self::capped`]), where that brings every edge within its error
    /// bound and `stack` folds space at none of their vertices; else those of
    /// `meshed`, whose smaller triangles and larger margin hold what the
    /// decimated ones cannot (a joint bent far; a fold, whose pixels are
    /// flagged where the meshed hull's rays meet it). A skin's triangles for
    /// any pose are always the meshed hull's: its later poses may turn a
    /// joint by any angle, which bends the decimated triangles at the crease
    /// past their margin (the 150° elbow, triangles chosen at rest: 0.059% of
    /// the pixels hit/miss against the meshed hull's 0.012%). docs/design.md,
    /// "The decimated hull of a deformed shape". `decimated` may be `None`
    /// where [`Self::tries_decimated`] says it is not tried (it is then not
    /// built); given `None` elsewhere, the meshed hull's triangles.
    pub fn on_fewest(
        meshed: &RestHull,
        decimated: Option<&RestHull>,
        stack: &DeformStack,
        settings: &HullSettings,
        chosen_for: ChosenFor,
    ) -> Self {
        let Some(decimated) = decimated.filter(|_| Self::tries_decimated(stack, chosen_for)) else {
            return Self::new(meshed, stack, settings);
        };
        let coarse = match chosen_for {
            ChosenFor::ThisPose => Self::new(decimated, stack, settings),
            ChosenFor::AnyPose => Self::capped(decimated, stack, settings),
        };
        let folds = coarse.rest.par_iter().any(|&x| is_folded(&stack.jacobian(x), DEFAULT_FOLD_DET));
        if coarse.is_within_bound() && !folds { coarse } else { Self::new(meshed, stack, settings) }
    }

    /// Whether [`Self::on_fewest`] tries the decimated hull for `stack`:
    /// all but a skin's triangles for any pose, which are the meshed hull's
    /// (a caller may then leave the decimated hull unbuilt and pass `None`).
    pub fn tries_decimated(stack: &DeformStack, chosen_for: ChosenFor) -> bool {
        let skinned = stack.layers.iter().any(|l| matches!(l, Deformer::Skin(_)));
        !(skinned && chosen_for == ChosenFor::AnyPose)
    }

    /// Deforms `hull` by `d` with `levels` rounds of uniform subdivision (every
    /// edge split): the baseline adaptive subdivision is measured against.
    pub fn uniform(hull: &RestHull, d: &(impl Deformation + Sync), levels: u32) -> Self {
        let settings = HullSettings { max_levels: levels, ..HullSettings::default() };
        Self::refine(hull, d, &settings, levels.min(super::MAX_HULL_LEVELS), f64::INFINITY, |_, _| true)
    }

    /// Splits, for at most `rounds` rounds, every edge `split(error,
    /// threshold)` asks for and every rest edge longer than `max_edge`.
    fn refine(
        hull: &RestHull,
        d: &(impl Deformation + Sync),
        settings: &HullSettings,
        rounds: u32,
        max_edge: f64,
        split: impl Fn(f64, f64) -> bool + Sync,
    ) -> Self {
        let mut rest = hull.positions.clone();
        let mut world: Vec<DVec3> = rest.par_iter().map(|&p| d.apply(p)).collect();
        let mut triangles = hull.triangles.clone();
        let mut stats = SubdivisionStats::default();
        let margin = hull.margin;
        // Every unique edge with its linearisation error over its threshold.
        // A vertex never moves once made, so an edge that outlives a round
        // keeps its judgement: only the edges a round made are judged.
        let mut known: HashMap<(u32, u32), (bool, f64)> = HashMap::new();
        let mut evaluate = |triangles: &[[u32; 3]], rest: &[DVec3], world: &[DVec3]| {
            let mut edges: Vec<(u32, u32)> = triangles
                .iter()
                .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
                .map(|(a, b)| (a.min(b), a.max(b)))
                .collect();
            edges.sort_unstable();
            edges.dedup();
            let new_edges: Vec<(u32, u32)> = edges.iter().copied().filter(|e| !known.contains_key(e)).collect();
            let new_judged: Vec<(bool, f64)> = new_edges
                .par_iter()
                .map(|&(a, b)| {
                    let (a, b) = (a as usize, b as usize);
                    let (e, t) = edge_error(d, rest[a], rest[b], world[a], world[b], margin, settings.error_fraction);
                    let ratio = if t > 0.0 {
                        e / t
                    } else if e > 0.0 {
                        f64::INFINITY
                    } else {
                        0.0
                    };
                    let long = rest[a].distance_squared(rest[b]) > max_edge * max_edge;
                    (split(e, t) || long, ratio)
                })
                .collect();
            known.extend(new_edges.into_iter().zip(new_judged));
            let judged: Vec<(bool, f64)> = edges.iter().map(|e| known[e]).collect();
            (edges, judged)
        };
        let worst = |judged: &[(bool, f64)]| judged.iter().map(|j| j.1).fold(0.0, f64::max);
        let mut settled = None;
        for _ in 0..rounds {
            if triangles.len() * 4 > settings.max_triangles.min(super::MAX_HULL_TRIANGLES) {
                stats.truncated = true;
                break;
            }
            let (edges, judged) = evaluate(&triangles, &rest, &world);
            let new_rest: Vec<DVec3> = edges
                .iter()
                .zip(&judged)
                .filter(|(_, j)| j.0)
                .map(|(&(a, b), _)| (rest[a as usize] + rest[b as usize]) * 0.5)
                .collect();
            if new_rest.is_empty() {
                // Every edge was just judged fine: that is the error left.
                settled = Some(worst(&judged));
                break;
            }
            let mut midpoint: HashMap<(u32, u32), u32> = HashMap::new();
            for (&(a, b), _) in edges.iter().zip(&judged).filter(|(_, j)| j.0) {
                midpoint.insert((a, b), (rest.len() + midpoint.len()) as u32);
            }
            world.extend(new_rest.par_iter().map(|&p| d.apply(p)).collect::<Vec<_>>());
            rest.extend(new_rest);
            stats.levels += 1;
            stats.split_edges += midpoint.len();
            let mid = |a: u32, b: u32| midpoint.get(&(a.min(b), a.max(b))).copied();
            let mut next = Vec::with_capacity(triangles.len() * 2);
            for t in &triangles {
                split_triangle(*t, [mid(t[0], t[1]), mid(t[1], t[2]), mid(t[2], t[0])], &mut next);
            }
            triangles = next;
        }
        // Stopped by a limit: judge the edges that are left once more.
        stats.worst_error_ratio = settled.unwrap_or_else(|| worst(&evaluate(&triangles, &rest, &world).1));
        // A vertex that is not finite in f32 (an invalid deformer, or one
        // finite in f64 but beyond f32's range) cannot be traced or bounded.
        let before = triangles.len();
        triangles.retain(|t| t.iter().all(|&i| representable(world[i as usize])));
        stats.dropped_triangles = before - triangles.len();
        let bvh = HullBvh::build(&world, &triangles);
        let bounds = Aabb::from_points(world.iter().copied().filter(|&p| representable(p)));
        DeformedHull { rest, world, triangles, margin, stats, bvh, bounds }
    }

    /// Whether subdivision brought every edge within its error threshold
    /// at this pose, with no triangle dropped.
    pub fn is_within_bound(&self) -> bool {
        self.stats.worst_error_ratio <= 1.0 && !self.stats.truncated && self.stats.dropped_triangles == 0
    }

    /// The same triangles under another deformation: rest vertices deformed by
    /// `d`, the BVH's boxes refit, no subdivision. This is the GPU's per-frame
    /// hull update (`hull_update.wgsl`) on the CPU. Triangles with a non-finite
    /// vertex stay in the list but are never met by a ray.
    pub fn redeform(&self, d: &(impl Deformation + Sync)) -> DeformedHull {
        let world: Vec<DVec3> = self.rest.par_iter().map(|&p| d.apply(p)).collect();
        let mut bvh = self.bvh.clone();
        bvh.refit(&world, &self.triangles);
        let bounds = Aabb::from_points(world.iter().copied().filter(|&p| representable(p)));
        let dropped = self.triangles.iter().filter(|t| t.iter().any(|&i| !representable(world[i as usize]))).count();
        let stats = SubdivisionStats { dropped_triangles: dropped, ..self.stats };
        DeformedHull {
            rest: self.rest.clone(),
            world,
            triangles: self.triangles.clone(),
            margin: self.margin,
            stats,
            bvh,
            bounds,
        }
    }

    /// World-space bounds of the deformed hull's vertices.
    pub fn bounds(&self) -> Aabb {
        self.bounds
    }
}

/// Splits one triangle by the midpoints present on its edges (`mids[k]` on the
/// edge from vertex `k` to `k + 1`), keeping its winding. Shared edges decide
/// alike in both neighbours, so the mesh stays free of cracks.
fn split_triangle(v: [u32; 3], mids: [Option<u32>; 3], out: &mut Vec<[u32; 3]>) {
    let count = mids.iter().filter(|m| m.is_some()).count();
    // Rotate so that the pattern starts at edge 0.
    let r = match count {
        1 => mids.iter().position(|m| m.is_some()).unwrap_or(0),
        2 => (mids.iter().position(|m| m.is_none()).unwrap_or(2) + 1) % 3,
        _ => 0,
    };
    let v = [v[r], v[(r + 1) % 3], v[(r + 2) % 3]];
    let m = [mids[r], mids[(r + 1) % 3], mids[(r + 2) % 3]];
    match (count, m) {
        (0, _) => out.push(v),
        (1, [Some(m0), _, _]) => {
            out.push([v[0], m0, v[2]]);
            out.push([m0, v[1], v[2]]);
        }
        (2, [Some(m0), Some(m1), None]) => {
            out.push([m0, v[1], m1]);
            out.push([v[0], m0, m1]);
            out.push([v[0], m1, v[2]]);
        }
        (3, [Some(m0), Some(m1), Some(m2)]) => {
            out.push([v[0], m0, m2]);
            out.push([m0, v[1], m1]);
            out.push([m2, m1, v[2]]);
            out.push([m0, m1, m2]);
        }
        _ => out.push(v),
    }
}

/// Whether a hull vertex can be held in the f32 of the BVH and the GPU, its
/// squares included ([`crate::math::MAX_COORDINATE`]).
pub(crate) fn representable(p: DVec3) -> bool {
    p.is_finite() && p.abs().max_element() <= crate::math::MAX_COORDINATE
}

//! Small linear-algebra helpers the deformations and tracers share.

use glam::{DMat3, DVec3};

/// The outer product `a bᵀ`.
#[inline]
pub fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// The cross-product matrix `[q]×`, so that `[q]× r = q × r`.
#[inline]
pub fn skew(q: DVec3) -> DMat3 {
    DMat3::from_cols(DVec3::new(0.0, q.z, -q.y), DVec3::new(-q.z, 0.0, q.x), DVec3::new(q.y, -q.x, 0.0))
}

/// The Frobenius norm `‖m‖_F`.
#[inline]
pub fn frobenius(m: &DMat3) -> f64 {
    (m.x_axis.length_squared() + m.y_axis.length_squared() + m.z_axis.length_squared()).sqrt()
}

/// Eigenvalues of a symmetric 3×3 matrix, in descending order (closed form,
/// the trigonometric solution of the characteristic cubic).
pub fn symmetric_eigenvalues(m: &DMat3) -> [f64; 3] {
    let (a00, a11, a22) = (m.x_axis.x, m.y_axis.y, m.z_axis.z);
    let (a01, a02, a12) = (m.y_axis.x, m.z_axis.x, m.z_axis.y);
    let off = a01 * a01 + a02 * a02 + a12 * a12;
    let q = (a00 + a11 + a22) / 3.0;
    if off <= 1e-30 * (q * q).max(1e-300) {
        let mut e = [a00, a11, a22];
        e.sort_by(|a, b| b.total_cmp(a));
        return e;
    }
    let p2 = (a00 - q).powi(2) + (a11 - q).powi(2) + (a22 - q).powi(2) + 2.0 * off;
    let p = (p2 / 6.0).sqrt();
    let b = (*m - DMat3::from_diagonal(DVec3::splat(q))) * (1.0 / p);
    let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let e0 = q + 2.0 * p * phi.cos();
    let e2 = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    let e1 = 3.0 * q - e0 - e2;
    [e0, e1, e2]
}

/// Singular values of `m`, in descending order: `σ_max`, `σ_mid`, `σ_min`.
pub fn singular_values(m: &DMat3) -> [f64; 3] {
    let e = symmetric_eigenvalues(&(m.transpose() * *m));
    [e[0].max(0.0).sqrt(), e[1].max(0.0).sqrt(), e[2].max(0.0).sqrt()]
}

/// Newton steps of [`sigma_max_bound`]: one leaves the bound within 10% of
/// `σ_max` (two: within 6%), and on lavapipe the second cost NLST's decided
/// pixels 5 to 8% of their time (docs/design.md, "Where lavapipe spends its
/// time").
pub const SIGMA_BOUND_NEWTON_STEPS: u32 = 1;

/// An upper bound of `σ_max(m)`, within 10% of it (the tracers'
/// hit test and closest approach, where a bound is what they need, at a
/// fraction of the closed form's cost: no `acos` or `cos`). The largest
/// eigenvalue of `A = mᵀm` is bounded by Gershgorin's discs, then brought
/// down by [`SIGMA_BOUND_NEWTON_STEPS`] Newton steps on `A`'s characteristic
/// polynomial: right of its largest root the polynomial rises and is
/// convex, so each step stays above the root; none goes below `A`'s largest
/// diagonal entry, itself a lower bound (rounding near a triple root). The
/// steps run on `A` divided by Gershgorin's bound, so the cubic's terms
/// stay near 1 (in the GPU's `f32` they would overflow from `σ_max` ≈ 3e6).
pub fn sigma_max_bound(m: &DMat3) -> f64 {
    let a = m.transpose() * *m;
    let (a00, a11, a22) = (a.x_axis.x, a.y_axis.y, a.z_axis.z);
    let (a01, a02, a12) = (a.y_axis.x.abs(), a.z_axis.x.abs(), a.z_axis.y.abs());
    let bound = (a00 + a01 + a02).max(a11 + a01 + a12).max(a22 + a02 + a12);
    if bound.is_nan() || bound <= 0.0 {
        // Zero, or not a number: nothing to improve on.
        return bound.max(0.0).sqrt();
    }
    let k = 1.0 / bound;
    let (a00, a11, a22, a01, a02, a12) = (a00 * k, a11 * k, a22 * k, a01 * k, a02 * k, a12 * k);
    let floor = a00.max(a11).max(a22);
    let trace = a00 + a11 + a22;
    let minors = a00 * a11 - a01 * a01 + a00 * a22 - a02 * a02 + a11 * a22 - a12 * a12;
    // det(A)/bound³ = (det(m)·bound^(−3/2))².
    let d = m.determinant() * k * k.sqrt();
    let det = d * d;
    let mut l = 1.0;
    for _ in 0..SIGMA_BOUND_NEWTON_STEPS {
        let p = ((l - trace) * l + minors) * l - det;
        let dp = (3.0 * l - 2.0 * trace) * l + minors;
        if p > 0.0 && dp > 0.0 {
            l = (l - p / dp).max(floor);
        }
    }
    (l * bound).max(0.0).sqrt()
}

/// Where the ray `o + t·d` (`t > 0`) meets the triangle `abc`, by
/// Möller–Trumbore in `f64`: its `t`, barycentrics `(u, v)` of `b` and `c`, and
/// whether it meets the side `(b − a) × (c − a)` faces head-on (`det > 0`).
/// Barycentrics may fall `slack` outside the triangle, so a ray along a shared
/// edge meets a neighbour rather than neither.
pub struct RayTriangleHit {
    /// The ray parameter.
    pub t: f64,
    /// Barycentric coordinate of `b`.
    pub u: f64,
    /// Barycentric coordinate of `c`.
    pub v: f64,
    /// Whether the ray meets the triangle's front (counter-clockwise) side.
    pub front: bool,
}

/// The barycentric slack the tracers' ray/triangle tests use.
pub const EDGE_SLACK: f64 = 1e-9;

/// See [`RayTriangleHit`].
pub fn ray_triangle(o: DVec3, d: DVec3, [a, b, c]: [DVec3; 3], slack: f64) -> Option<RayTriangleHit> {
    let (e1, e2) = (b - a, c - a);
    let pv = d.cross(e2);
    let det = e1.dot(pv);
    if det.abs() < 1e-300 {
        return None;
    }
    let inv = 1.0 / det;
    let tv = o - a;
    let u = tv.dot(pv) * inv;
    if !(-slack..=1.0 + slack).contains(&u) {
        return None;
    }
    let qv = tv.cross(e1);
    let v = d.dot(qv) * inv;
    if v < -slack || u + v > 1.0 + slack {
        return None;
    }
    let t = e2.dot(qv) * inv;
    if t <= 0.0 || !t.is_finite() {
        return None;
    }
    // det = −d·(e1 × e2): positive when the ray meets the front side head-on.
    Some(RayTriangleHit { t, u, v, front: det > 0.0 })
}

/// Solves `m x = b`; `None` where `m` is singular (or nearly, relative to its size)
/// or the input is not finite.
#[inline]
pub fn solve(m: &DMat3, b: DVec3) -> Option<DVec3> {
    let det = m.determinant();
    let scale = frobenius(m).powi(3);
    if !det.is_finite() || det.abs() <= 1e-14 * scale || !b.is_finite() {
        return None;
    }
    // Cramer's rule via the adjugate: cheaper than a general inverse.
    let c0 = m.y_axis.cross(m.z_axis);
    let c1 = m.z_axis.cross(m.x_axis);
    let c2 = m.x_axis.cross(m.y_axis);
    Some(DVec3::new(c0.dot(b), c1.dot(b), c2.dot(b)) / det)
}

/// An axis-aligned bounding box; empty when `min > max` on some axis.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Aabb {
    /// The smallest corner.
    pub min: DVec3,
    /// The largest corner.
    pub max: DVec3,
}

impl Aabb {
    /// The box that holds nothing.
    pub const EMPTY: Aabb = Aabb { min: DVec3::INFINITY, max: DVec3::NEG_INFINITY };
    /// The box that holds everything.
    pub const EVERYTHING: Aabb = Aabb { min: DVec3::NEG_INFINITY, max: DVec3::INFINITY };

    /// The box of a set of points.
    pub fn from_points(points: impl IntoIterator<Item = DVec3>) -> Aabb {
        points.into_iter().fold(Aabb::EMPTY, |b, p| Aabb { min: b.min.min(p), max: b.max.max(p) })
    }
    /// Whether the box holds no point.
    pub fn is_empty(&self) -> bool {
        self.min.cmpgt(self.max).any()
    }
    /// Whether the box is non-empty and finite.
    pub fn is_bounded(&self) -> bool {
        !self.is_empty() && self.min.is_finite() && self.max.is_finite()
    }
    /// The smallest box holding both.
    pub fn union(&self, o: &Aabb) -> Aabb {
        Aabb { min: self.min.min(o.min), max: self.max.max(o.max) }
    }
    /// The overlap of both.
    pub fn intersection(&self, o: &Aabb) -> Aabb {
        Aabb { min: self.min.max(o.min), max: self.max.min(o.max) }
    }
    /// The box grown by `d` on every side.
    pub fn expanded(&self, d: f64) -> Aabb {
        if self.is_empty() {
            return *self;
        }
        Aabb { min: self.min - DVec3::splat(d), max: self.max + DVec3::splat(d) }
    }
    /// The length of the diagonal: the object size errors are measured against.
    pub fn diagonal(&self) -> f64 {
        if self.is_empty() { 0.0 } else { (self.max - self.min).length() }
    }
    /// The centre.
    pub fn center(&self) -> DVec3 {
        (self.min + self.max) * 0.5
    }
    /// The eight corners.
    pub fn corners(&self) -> [DVec3; 8] {
        let (a, b) = (self.min, self.max);
        [
            DVec3::new(a.x, a.y, a.z),
            DVec3::new(b.x, a.y, a.z),
            DVec3::new(a.x, b.y, a.z),
            DVec3::new(b.x, b.y, a.z),
            DVec3::new(a.x, a.y, b.z),
            DVec3::new(b.x, a.y, b.z),
            DVec3::new(a.x, b.y, b.z),
            DVec3::new(b.x, b.y, b.z),
        ]
    }
    /// The parameter interval `[t0, t1]` in which the ray `o + t d` is inside the
    /// box, or `None`.
    pub fn ray_interval(&self, o: DVec3, d: DVec3) -> Option<(f64, f64)> {
        let inv = d.recip();
        let ta = (self.min - o) * inv;
        let tb = (self.max - o) * inv;
        // NaN from 0·∞ (ray in a slab's plane) must not shrink the interval.
        let lo = ta.min(tb);
        let hi = ta.max(tb);
        let t0 = [lo.x, lo.y, lo.z].into_iter().filter(|v| !v.is_nan()).fold(f64::NEG_INFINITY, f64::max);
        let t1 = [hi.x, hi.y, hi.z].into_iter().filter(|v| !v.is_nan()).fold(f64::INFINITY, f64::min);
        (t0 <= t1).then_some((t0, t1))
    }
}

/// The largest coordinate a shape's bounds or a hull vertex may have: squares
/// of coordinates (areas in the BVH builder, dot products on the GPU) stay
/// finite in f32 below about 1.8e19.
pub const MAX_COORDINATE: f64 = 1e18;

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn singular_values_of_known_matrices() {
        let m = DMat3::from_diagonal(DVec3::new(3.0, -2.0, 0.5));
        let s = singular_values(&m);
        assert!((s[0] - 3.0).abs() < 1e-12 && (s[1] - 2.0).abs() < 1e-12 && (s[2] - 0.5).abs() < 1e-12);
        // A rotation times a diagonal keeps the singular values.
        let r = DMat3::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 0.7);
        let s = singular_values(&(r * DMat3::from_diagonal(DVec3::new(4.0, 1.0, 0.25)) * r.transpose()));
        assert!((s[0] - 4.0).abs() < 1e-10 && (s[1] - 1.0).abs() < 1e-10 && (s[2] - 0.25).abs() < 1e-10, "{s:?}");
        // A shear: σ_max σ_mid σ_min = |det|, σ_max² + σ_mid² + σ_min² = ‖m‖_F².
        let m = DMat3::from_cols(DVec3::new(1.0, 0.3, -0.2), DVec3::new(2.0, 1.0, 0.1), DVec3::new(0.0, 0.5, 1.5));
        let s = singular_values(&m);
        assert!((s[0] * s[1] * s[2] - m.determinant().abs()).abs() < 1e-10);
        assert!((s.iter().map(|v| v * v).sum::<f64>() - frobenius(&m).powi(2)).abs() < 1e-10);
    }

    #[test]
    fn the_sigma_max_bound_is_above_and_near_the_largest_singular_value() {
        let r = DMat3::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 0.7);
        let s = DMat3::from_axis_angle(DVec3::new(-2.0, 0.5, 1.0).normalize(), 1.9);
        let shear = DMat3::from_cols(DVec3::new(1.0, 0.3, -0.2), DVec3::new(2.0, 1.0, 0.1), DVec3::new(0.0, 0.5, 1.5));
        let stretch = DMat3::from_diagonal(DVec3::new(4.0, 1.0, 0.25));
        for m in [
            DMat3::IDENTITY,
            r,
            r * 3.0,
            r * stretch * s,
            r * shear,
            shear,
            r * DMat3::from_diagonal(DVec3::new(2.0, 2.0, 0.5)) * s,
            DMat3::from_cols(DVec3::X, DVec3::X, DVec3::Z),
            DMat3::ZERO,
            // Scaled far up and down (the cubic runs in units of the bound: in
            // the GPU's f32 it would overflow unscaled from σ_max ≈ 3e6).
            r * stretch * s * 1e8,
            r * shear * 1e-8,
        ] {
            let (bound, exact) = (sigma_max_bound(&m), singular_values(&m)[0]);
            assert!(bound >= exact * (1.0 - 1e-12) && bound <= exact * 1.10 + 1e-12, "{m:?}: {bound} against {exact}");
        }
        // Random ones: rotation · stretch (each factor up to e^±3) · rotation,
        // and matrices of independent entries in [-1, 1].
        let mut rng = rand::rngs::SmallRng::seed_from_u64(7);
        for i in 0..30_000 {
            let m = if i % 3 == 0 {
                DMat3::from_cols_array(&std::array::from_fn(|_| rng.random::<f64>() * 2.0 - 1.0))
            } else {
                let turn = |rng: &mut rand::rngs::SmallRng| {
                    let axis = DVec3::new(rng.random(), rng.random(), rng.random()) - 0.5;
                    DMat3::from_axis_angle(axis.normalize_or(DVec3::X), rng.random::<f64>() * 6.3)
                };
                let stretch = DVec3::new(rng.random(), rng.random(), rng.random()).map(|u| (6.0 * u - 3.0).exp());
                turn(&mut rng) * DMat3::from_diagonal(stretch) * turn(&mut rng)
            };
            let (bound, exact) = (sigma_max_bound(&m), singular_values(&m)[0]);
            assert!(bound >= exact * (1.0 - 1e-12) && bound <= exact * 1.10, "{m:?}: {bound} against {exact}");
        }
        // Exact where mᵀm is diagonal: scaled rotations, and the identity.
        assert_eq!(sigma_max_bound(&DMat3::IDENTITY), 1.0);
        assert!((sigma_max_bound(&(r * 3.0)) - 3.0).abs() < 1e-12);
    }

    #[test]
    fn solve_matches_inverse_and_rejects_singular() {
        let m = DMat3::from_cols(DVec3::new(2.0, 0.1, 0.0), DVec3::new(0.3, 1.0, 0.2), DVec3::new(0.0, -0.4, 3.0));
        let b = DVec3::new(1.0, -2.0, 0.5);
        let x = solve(&m, b).unwrap();
        assert!((m * x - b).length() < 1e-12);
        assert!(solve(&DMat3::from_cols(DVec3::X, DVec3::X, DVec3::Z), b).is_none());
        assert!(solve(&m, DVec3::NAN).is_none());
    }

    #[test]
    fn skew_is_the_cross_product() {
        let q = DVec3::new(0.3, -1.0, 2.0);
        let r = DVec3::new(1.5, 0.2, -0.7);
        assert!((skew(q) * r - q.cross(r)).length() < 1e-15);
    }

    #[test]
    fn ray_interval_of_a_box() {
        let b = Aabb { min: DVec3::splat(-1.0), max: DVec3::splat(1.0) };
        let (t0, t1) = b.ray_interval(DVec3::new(0.0, 0.0, -5.0), DVec3::Z).unwrap();
        assert!((t0 - 4.0).abs() < 1e-12 && (t1 - 6.0).abs() < 1e-12);
        assert!(b.ray_interval(DVec3::new(3.0, 0.0, -5.0), DVec3::Z).is_none());
    }
}

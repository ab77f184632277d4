//! The CPU interpreter of [`SdfProgram`]: distance and gradient, in `f64`.

use glam::{DMat3, DVec2, DVec3, Vec3Swizzles};

use super::SdfProgram;
use super::opcode::{MAX_STACK, Op, PRIMITIVE_HEADER_LEN};

impl SdfProgram {
    /// The signed distance (or bound) at rest-space point `p`.
    pub fn distance(&self, p: DVec3) -> f64 {
        let k = self.constants();
        let c = |i: usize| k[i] as f64;
        let mut stack = [0.0f64; MAX_STACK];
        let mut top = 0usize;
        for &word in self.code() {
            let (v, o) = Op::decode(word);
            // Programs are validated on construction: every opcode is known.
            let Some(op) = Op::from_u32(v) else { return f64::NAN };
            if op.is_primitive() {
                let m = DMat3::from_cols(
                    DVec3::new(c(o), c(o + 1), c(o + 2)),
                    DVec3::new(c(o + 3), c(o + 4), c(o + 5)),
                    DVec3::new(c(o + 6), c(o + 7), c(o + 8)),
                );
                let q = m * p + DVec3::new(c(o + 9), c(o + 10), c(o + 11));
                let s = c(o + 12);
                let a = o + PRIMITIVE_HEADER_LEN;
                let d = match op {
                    Op::Sphere => q.length() - c(a),
                    Op::Box => cuboid(q, DVec3::new(c(a), c(a + 1), c(a + 2))),
                    Op::Capsule => capsule(
                        q,
                        DVec3::new(c(a), c(a + 1), c(a + 2)),
                        DVec3::new(c(a + 3), c(a + 4), c(a + 5)),
                        c(a + 6),
                    ),
                    Op::Cylinder => cylinder(q, c(a), c(a + 1)),
                    Op::Torus => DVec2::new(q.xz().length() - c(a), q.y).length() - c(a + 1),
                    Op::Plane => q.dot(DVec3::new(c(a), c(a + 1), c(a + 2))) - c(a + 3),
                    Op::Cone => cone(q, c(a), c(a + 1)),
                    Op::Ellipsoid => ellipsoid(q, DVec3::new(c(a), c(a + 1), c(a + 2))),
                    _ => f64::NAN,
                };
                stack[top] = s * d;
                top += 1;
                continue;
            }
            let operand = if op.operand_count() > 0 { c(o) } else { 0.0 };
            if op.pops() == 1 {
                let v = stack[top - 1];
                stack[top - 1] = match op {
                    Op::Round => v - operand,
                    Op::Onion => v.abs() - operand,
                    _ => f64::NAN,
                };
                continue;
            }
            let (a, b) = (stack[top - 2], stack[top - 1]);
            top -= 1;
            stack[top - 1] = match op {
                Op::Union => a.min(b),
                Op::Intersection => a.max(b),
                Op::Subtraction => a.max(-b),
                Op::SmoothUnion => smooth_min(a, b, operand),
                Op::SmoothIntersection => -smooth_min(-a, -b, operand),
                Op::SmoothSubtraction => -smooth_min(-a, b, operand),
                _ => f64::NAN,
            };
        }
        stack[0]
    }

    /// The gradient `∇f(p)` by the four-point tetrahedron stencil with step `h`
    /// (exact for linear fields; the GPU uses the same stencil).
    pub fn gradient(&self, p: DVec3, h: f64) -> DVec3 {
        TETRAHEDRON.iter().fold(DVec3::ZERO, |g, &k| g + k * self.distance(p + k * h)) / (4.0 * h)
    }

    /// The stencil step the tracers use for normals: small against the shape, large
    /// against `f64` rounding.
    pub fn gradient_step(&self) -> f64 {
        let size = self.size();
        if size.is_finite() && size > 0.0 { 1e-6 * size } else { 1e-6 }
    }
}

/// The tetrahedron stencil's directions.
pub(crate) const TETRAHEDRON: [DVec3; 4] =
    [DVec3::new(1.0, -1.0, -1.0), DVec3::new(-1.0, -1.0, 1.0), DVec3::new(-1.0, 1.0, -1.0), DVec3::new(1.0, 1.0, 1.0)];

/// Quadratic smooth minimum: `min(a, b) − h²k/4`, `h = max(k − |a − b|, 0)/k`.
/// Its partial derivatives are a convex pair, so it keeps 1-Lipschitz inputs
/// 1-Lipschitz.
fn smooth_min(a: f64, b: f64, k: f64) -> f64 {
    if k <= 0.0 {
        return a.min(b);
    }
    let h = (k - (a - b).abs()).max(0.0) / k;
    a.min(b) - h * h * k * 0.25
}

fn cuboid(p: DVec3, b: DVec3) -> f64 {
    let q = p.abs() - b;
    q.max(DVec3::ZERO).length() + q.max_element().min(0.0)
}

fn capsule(p: DVec3, a: DVec3, b: DVec3, r: f64) -> f64 {
    let (pa, ba) = (p - a, b - a);
    let len2 = ba.length_squared();
    let h = if len2 > 0.0 { (pa.dot(ba) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (pa - ba * h).length() - r
}

fn cylinder(p: DVec3, r: f64, half_height: f64) -> f64 {
    let d = DVec2::new(p.xz().length() - r, p.y.abs() - half_height);
    d.max_element().min(0.0) + d.max(DVec2::ZERO).length()
}

/// Exact cone: in the half-plane `(ρ, y)` the shape is the triangle with corners
/// `(0, −h/2)`, `(r, −h/2)`, `(0, h/2)`; its axis edge is no surface, so the
/// distance is to the base and slant edges only.
fn cone(p: DVec3, r: f64, h: f64) -> f64 {
    let q = DVec2::new(p.xz().length(), p.y);
    let base_y = -0.5 * h;
    let to_base = DVec2::new(q.x - q.x.clamp(0.0, r), q.y - base_y).length();
    let corner = DVec2::new(r, base_y);
    let slant = DVec2::new(-r, h);
    let w = q - corner;
    let t = (w.dot(slant) / slant.length_squared()).clamp(0.0, 1.0);
    let to_slant = (w - slant * t).length();
    let inside = q.y > base_y && q.y < -base_y && q.x < r * (0.5 * h - q.y) / h;
    let d = to_base.min(to_slant);
    if inside { -d } else { d }
}

/// `(|p/r| − 1)·min(r)`: `|p/r|` is `1/min(r)`-Lipschitz, so this is a bound.
/// Outside, `g/|∇g|` of the convex `g = |p/r| − 1` (a convex function lies
/// above its tangent plane, so this never exceeds the distance, and it is
/// exact at the surface: `(|p/r| − 1)·min(r)` is a bound so weak near a thin
/// ellipsoid's rim that sphere tracers stop there short of the surface).
/// Inside, `(|p/r| − 1)·min(r)`, a bound by the Lipschitz constant.
fn ellipsoid(p: DVec3, r: DVec3) -> f64 {
    let k0 = (p / r).length();
    let k1 = (p / (r * r)).length();
    if k0 > 1.0 && k1 > 0.0 { k0 * (k0 - 1.0) / k1 } else { (k0 - 1.0) * r.min_element() }
}

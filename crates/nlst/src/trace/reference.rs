//! The independent reference (METHOD.md §6): march the world ray in tiny steps,
//! evaluate `f(D⁻¹(x(t)))` with continuation Newton (each solve from the last,
//! residual < 1e-9 of the size), find the first sign change, bisect. It never
//! integrates the ODE, so it can judge NLST. It marches only inside the
//! deformed hull's segments, each from its own inverse at the entry; a hull
//! entry that is already inside the shape is flagged, not trusted.

use glam::DVec3;

use super::{Outcome, Ray, TraceResult, TraceSettings, TraceStats, TraceTarget, follow, hit};
use crate::deform::{Deformation, InverseSettings, invert_along};

/// Bisection steps: the bracket shrinks below 1e-12 of a march step.
const BISECTIONS: u32 = 48;

pub(super) fn trace(target: &TraceTarget, ray: &Ray, settings: &TraceSettings) -> TraceResult {
    let mut stats = TraceStats::default();
    let size = target.sdf.size().max(1e-9);
    let tol = 1e-9 * size;
    let inv = InverseSettings { tolerance: tol, max_iterations: 64, fold_det: settings.fold_det };
    let dt = settings.reference_step * size;
    // Each interval inside the deformed hull is marched on its own, from a fresh
    // inverse at its entry: outside the hull `D` need not be injective (skinning
    // and bends fold far from the shape), and no surface lies there.
    for (index, seg) in target.hull.segments(ray.origin, ray.dir).iter().enumerate() {
        stats.segments += 1;
        let entry = if seg.starts_inside {
            invert_along(target.deformation, ray.at(seg.t_exit), seg.rest_exit, ray.origin, 64, &inv, &mut stats.jac_evals)
        } else {
            let guess_world = target.deformation.apply(seg.rest_guess);
            invert_along(target.deformation, guess_world, seg.rest_guess, ray.at(seg.t_enter), 8, &inv, &mut stats.jac_evals)
        };
        let Ok(mut x) = entry else { return TraceResult::ended(Outcome::Failed, stats) };
        let mut f_prev = target.sdf.distance(x);
        stats.sdf_evals += 1;
        if f_prev <= 0.0 {
            // The hull entry is inside the shape: the hull is broken here.
            return TraceResult::ended(Outcome::Failed, stats);
        }
        let mut t_prev = seg.t_enter;
        while t_prev < seg.t_exit {
            stats.steps += 1;
            let t = (t_prev + dt).min(seg.t_exit);
            let (xn, _) = match follow(target.deformation, ray.at(t), x, tol, settings, &mut stats) {
                Ok(s) => s,
                Err(outcome) => return TraceResult::ended(outcome, stats),
            };
            let f = target.sdf.distance(xn);
            stats.sdf_evals += 1;
            if f <= 0.0 {
                return bisect(target, ray, settings, (t_prev, x, f_prev), (t, xn, f), tol, index as u32, stats);
            }
            (t_prev, x, f_prev) = (t, xn, f);
        }
    }
    TraceResult::ended(Outcome::Miss, stats)
}

/// Shrinks the bracket `f(a) > 0 ≥ f(b)` to the crossing.
fn bisect(target: &TraceTarget, ray: &Ray, settings: &TraceSettings, mut a: (f64, DVec3, f64), mut b: (f64, DVec3, f64), tol: f64, segment: u32, mut stats: TraceStats) -> TraceResult {
    for _ in 0..BISECTIONS {
        let t = 0.5 * (a.0 + b.0);
        let (x, _) = match follow(target.deformation, ray.at(t), a.1, tol, settings, &mut stats) {
            Ok(s) => s,
            Err(outcome) => return TraceResult::ended(outcome, stats),
        };
        let f = target.sdf.distance(x);
        stats.sdf_evals += 1;
        if f > 0.0 { a = (t, x, f) } else { b = (t, x, f) }
    }
    // Linear interpolation of the final bracket: exact to far below a pixel.
    let w = a.2 / (a.2 - b.2);
    let t = a.0 + (b.0 - a.0) * w;
    let x = a.1.lerp(b.1, w);
    hit(target, ray, x, t, 0.0, segment, false, stats)
}

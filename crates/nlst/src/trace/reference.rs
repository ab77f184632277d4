//! The independent reference (docs/method.md, section 7): march the world ray in tiny steps,
//! evaluate `f(D⁻¹(x(t)))` with continuation Newton (each solve from the last,
//! residual < 1e-9 of the size), find the first sign change, bisect. It never
//! integrates the ODE, so it can judge NLST. It marches only inside the
//! deformed hull's segments, each from its own inverse at the entry; a hull
//! entry that is already inside the shape is flagged, not trusted.

use super::{Outcome, Ray, Sample, TraceResult, TraceSettings, TraceStats, TraceTarget, follow, hit};
use crate::deform::{Deformation, InverseError, InverseSettings, invert_along};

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
            invert_along(
                target.deformation,
                ray.at(seg.t_exit),
                seg.rest_exit,
                ray.origin,
                64,
                &inv,
                &mut stats.jac_evals,
            )
        } else {
            let guess_world = target.deformation.apply(seg.rest_guess);
            invert_along(
                target.deformation,
                guess_world,
                seg.rest_guess,
                ray.at(seg.t_enter),
                8,
                &inv,
                &mut stats.jac_evals,
            )
        };
        let x = match entry {
            Ok(x) => x,
            Err(InverseError::Folded) => return TraceResult::ended(Outcome::FoldOver, stats),
            Err(_) => return TraceResult::ended(Outcome::Failed, stats),
        };
        let mut prev = Sample { t: seg.t_enter, rest: x, distance: target.sdf.distance(x) };
        stats.sdf_evals += 1;
        if prev.distance <= 0.0 {
            // The hull entry is inside the shape: the hull is broken here.
            return TraceResult::ended(Outcome::Failed, stats);
        }
        while prev.t < seg.t_exit {
            stats.steps += 1;
            let t = (prev.t + dt).min(seg.t_exit);
            let (xn, _) = match follow(target.deformation, ray.at(t), prev.rest, tol, settings, &mut stats) {
                Ok(s) => s,
                Err(outcome) => return TraceResult::ended(outcome, stats),
            };
            let next = Sample { t, rest: xn, distance: target.sdf.distance(xn) };
            stats.sdf_evals += 1;
            if next.distance <= 0.0 {
                return bisect(target, ray, settings, prev, next, index as u32, stats);
            }
            prev = next;
        }
    }
    TraceResult::ended(Outcome::Miss, stats)
}

/// Shrinks the bracket `f(a) > 0 ≥ f(b)` to the crossing.
fn bisect(
    target: &TraceTarget,
    ray: &Ray,
    settings: &TraceSettings,
    mut a: Sample,
    mut b: Sample,
    segment: u32,
    mut stats: TraceStats,
) -> TraceResult {
    let tol = 1e-9 * target.sdf.size().max(1e-9);
    for _ in 0..BISECTIONS {
        let t = 0.5 * (a.t + b.t);
        let (x, _) = match follow(target.deformation, ray.at(t), a.rest, tol, settings, &mut stats) {
            Ok(s) => s,
            Err(outcome) => return TraceResult::ended(outcome, stats),
        };
        let mid = Sample { t, rest: x, distance: target.sdf.distance(x) };
        stats.sdf_evals += 1;
        if mid.distance > 0.0 { a = mid } else { b = mid }
    }
    // Linear interpolation of the final bracket: exact to far below a pixel.
    let w = a.distance / (a.distance - b.distance);
    let at = Sample { t: a.t + (b.t - a.t) * w, rest: a.rest.lerp(b.rest, w), distance: 0.0 };
    hit(target, ray, at, segment, false, None, stats)
}

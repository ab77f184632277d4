//! The inverse-mapping baselines: march the straight world ray, evaluate
//! `f(D⁻¹(x))` by continuation Newton, and step `λ·f` as if it were a world
//! distance. Stretching makes these steps overshoot (holes); `λ < 1` trades
//! that for many more steps, with no guarantee.

use super::{
    HitJacobian, Outcome, Ray, Sample, TraceResult, TraceSettings, TraceStats, TraceTarget, follow, hit, hit_epsilon,
    segment_start,
};
use crate::math::sigma_max_bound;

pub(super) fn trace(target: &TraceTarget, ray: &Ray, settings: &TraceSettings, lambda: f64) -> TraceResult {
    let mut stats = TraceStats::default();
    let size = target.sdf.size();
    for (index, seg) in target.hull.segments(ray.origin, ray.dir).iter().enumerate() {
        stats.segments += 1;
        let (mut x, mut t, _) = match segment_start(target, ray, seg, settings, &mut stats) {
            Ok(s) => s,
            Err(outcome) => return TraceResult::ended(outcome, stats),
        };
        loop {
            if stats.steps >= settings.max_steps {
                return TraceResult::ended(Outcome::BudgetExhausted, stats);
            }
            stats.steps += 1;
            let eps_world = hit_epsilon(ray, t, settings, size);
            // Solve D(x̂) = o + tω well below the hit threshold.
            let (xn, j) = match follow(target.deformation, ray.at(t), x, 0.01 * eps_world, settings, &mut stats) {
                Ok(s) => s,
                Err(outcome) => return TraceResult::ended(outcome, stats),
            };
            x = xn;
            let r = target.sdf.distance(x);
            stats.sdf_evals += 1;
            if !r.is_finite() {
                return TraceResult::ended(Outcome::Failed, stats);
            }
            // Overshooting into the shape (r < 0) also stops here: a wrong hit.
            if r < eps_world / sigma_max_bound(&j) {
                return hit(
                    target,
                    ray,
                    Sample { t, rest: x, distance: r },
                    index as u32,
                    true,
                    HitJacobian::Evaluate,
                    stats,
                );
            }
            if t > seg.t_exit + eps_world {
                break;
            }
            t += lambda * r;
        }
    }
    TraceResult::ended(Outcome::Miss, stats)
}

//! Ordinary sphere tracing of the undeformed shape: the cost floor.

use super::{
    Closest, MAX_REFINE, Outcome, Ray, TraceResult, TraceSettings, TraceStats, TraceTarget, hit_epsilon, world_normal,
};
use glam::DMat3;

pub(super) fn trace(target: &TraceTarget, ray: &Ray, settings: &TraceSettings) -> TraceResult {
    let mut stats = TraceStats::default();
    let mut closest = Closest::default();
    let size = target.sdf.size();
    for (index, seg) in target.rest_hull.segments(ray.origin, ray.dir).iter().enumerate() {
        stats.segments += 1;
        let mut t = seg.t_enter;
        loop {
            if stats.steps >= settings.max_steps {
                return TraceResult::ended(Outcome::BudgetExhausted, stats);
            }
            stats.steps += 1;
            let x = ray.at(t);
            let r = target.sdf.distance(x);
            stats.sdf_evals += 1;
            if !r.is_finite() {
                return TraceResult::ended(Outcome::Failed, stats);
            }
            closest.note(r, t, ray);
            let eps = hit_epsilon(ray, t, settings, size);
            if r < eps {
                return undeformed_hit(target, ray, t, r, index as u32, stats);
            }
            if t > seg.t_exit + eps {
                break;
            }
            t += r;
        }
    }
    TraceResult { closest, ..TraceResult::ended(Outcome::Miss, stats) }
}

/// The same hit refinement as the deformed tracers', with `J = I`.
fn undeformed_hit(
    target: &TraceTarget,
    ray: &Ray,
    mut t: f64,
    r: f64,
    segment: u32,
    mut stats: TraceStats,
) -> TraceResult {
    let g = target.sdf.gradient(ray.at(t), target.sdf.gradient_step());
    stats.sdf_evals += 4;
    let slope = g.dot(ray.dir);
    if r > 0.0 && slope < -0.05 * g.length() {
        t += (r / -slope).min(MAX_REFINE * r);
    }
    let normal = world_normal(g, &DMat3::IDENTITY);
    TraceResult { outcome: Outcome::Hit, t, normal, rest: ray.at(t), segment, stats, ..Default::default() }
}

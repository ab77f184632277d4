//! The independent reference (docs/method.md, section 7): march the world ray in tiny steps,
//! evaluate `f(D⁻¹(x(t)))` with continuation Newton (each solve from the last,
//! residual < 1e-9 of the size), find the first sign change, bisect. It never
//! integrates the ODE, so it can judge NLST. It marches only inside the
//! deformed hull's segments, each from its own inverse at the entry; a hull
//! entry that is already inside the shape is flagged, not trusted.
//!
//! A step whose two samples are both outside can still cross a sliver of the
//! shape thinner than the step. `f` is 1-Lipschitz in rest space, so a step
//! whose rest-space path is shorter than `f(a) + f(b)` cannot; any other step
//! is halved, and each half judged the same way, first half first, so the
//! march cannot miss what it judges.

use glam::DVec3;

use super::{
    HitJacobian, MAX_REFERENCE_SAMPLES, Outcome, Ray, Sample, TraceResult, TraceSettings, TraceStats, TraceTarget,
    follow, hit,
};
use crate::deform::{Deformation, InverseError, InverseSettings, invert_along};
use crate::math::solve;

/// Bisection steps: the bracket shrinks below 1e-12 of a march step.
const BISECTIONS: u32 = 48;

/// How often a march step is halved to clear it of slivers: down to 1e-12 of
/// a step. Only the halves the bound cannot clear are halved again, so a ray
/// through a thin sheet costs about two samples per level...
const SLIVER_DEPTH: u32 = 40;

/// ...and a ray that grazes a surface for a long way, where many halves stay
/// unclear, stops halving after this many samples in one march step.
const SLIVER_SAMPLES: u32 = 2048;

/// The rest-space path between two samples is bounded by the step times the
/// larger rest speed `|J⁻¹ω|` of its ends, times this margin for the speed's
/// change along a step of 0.001 of the size.
const PATH_MARGIN: f64 = 2.0;

/// A sample of the march, with the rest speed `|J⁻¹ω|` there.
#[derive(Clone, Copy)]
struct Marched {
    at: Sample,
    speed: f64,
}

/// What marching one step between two samples needs.
struct March<'a> {
    target: &'a TraceTarget<'a>,
    ray: &'a Ray,
    settings: &'a TraceSettings,
    tol: f64,
}

impl March<'_> {
    /// The sample at ray parameter `t`, continued from `from`.
    fn sample(&self, t: f64, from: DVec3, stats: &mut TraceStats) -> Result<Marched, Outcome> {
        let (x, j) = follow(self.target.deformation, self.ray.at(t), from, self.tol, self.settings, stats)?;
        stats.sdf_evals += 1;
        let speed = solve(&j, self.ray.dir).map_or(f64::INFINITY, |v| v.length());
        Ok(Marched { at: Sample { t, rest: x, distance: self.target.sdf.distance(x) }, speed })
    }

    /// The first sign change of `f` in the step `a → b` (`f(a) > 0`), as a
    /// bracket, or `None` where the step is clear of the shape.
    /// `budget` counts the samples this march step may still take.
    fn first_crossing(
        &self,
        a: Marched,
        b: Marched,
        depth: u32,
        budget: &mut u32,
        stats: &mut TraceStats,
    ) -> Result<Option<(Sample, Sample)>, Outcome> {
        let path = PATH_MARGIN * (b.at.t - a.at.t) * a.speed.max(b.speed);
        if b.at.distance > 0.0 && a.at.distance + b.at.distance > path {
            return Ok(None);
        }
        if depth == SLIVER_DEPTH || *budget == 0 || stats.steps >= MAX_REFERENCE_SAMPLES {
            return Ok((b.at.distance <= 0.0).then_some((a.at, b.at)));
        }
        *budget -= 1;
        stats.steps += 1;
        let mid = self.sample(0.5 * (a.at.t + b.at.t), a.at.rest, stats)?;
        if mid.at.distance <= 0.0 {
            return Ok(Some(self.first_crossing(a, mid, depth + 1, budget, stats)?.unwrap_or((a.at, mid.at))));
        }
        match self.first_crossing(a, mid, depth + 1, budget, stats)? {
            Some(found) => Ok(Some(found)),
            None => self.first_crossing(mid, b, depth + 1, budget, stats),
        }
    }
}

pub(super) fn trace(target: &TraceTarget, ray: &Ray, settings: &TraceSettings) -> TraceResult {
    let mut stats = TraceStats::default();
    let size = target.sdf.size().max(1e-9);
    let tol = 1e-9 * size;
    let inv = InverseSettings { tolerance: tol, max_iterations: 64, fold_det: settings.fold_det };
    // The step is a fraction of the shape's size, grown by as much as the
    // deformation grows the hull, so a deformation that scales the shape up
    // does not multiply the steps; MAX_REFERENCE_SAMPLES bounds the rest.
    let growth = target.hull.bounds().diagonal() / target.rest_hull.bounds().diagonal();
    let dt = settings.reference_step * size * if growth.is_finite() { growth.max(1.0) } else { 1.0 };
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
        let march = March { target, ray, settings, tol };
        let j = target.deformation.jacobian(x);
        stats.jac_evals += 1;
        let speed = solve(&j, ray.dir).map_or(f64::INFINITY, |v| v.length());
        let mut prev = Marched { at: Sample { t: seg.t_enter, rest: x, distance: target.sdf.distance(x) }, speed };
        stats.sdf_evals += 1;
        if prev.at.distance <= 0.0 {
            // The hull entry is inside the shape: the hull is broken here.
            return TraceResult::ended(Outcome::Failed, stats);
        }
        while prev.at.t < seg.t_exit {
            if stats.steps >= MAX_REFERENCE_SAMPLES {
                return TraceResult::ended(Outcome::BudgetExhausted, stats);
            }
            stats.steps += 1;
            let t = (prev.at.t + dt).min(seg.t_exit);
            let next = match march.sample(t, prev.at.rest, &mut stats) {
                Ok(s) => s,
                Err(outcome) => return TraceResult::ended(outcome, stats),
            };
            match march.first_crossing(prev, next, 0, &mut { SLIVER_SAMPLES }, &mut stats) {
                Ok(Some((a, b))) => return bisect(target, ray, settings, a, b, index as u32, stats),
                Ok(None) => prev = next,
                Err(outcome) => return TraceResult::ended(outcome, stats),
            }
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
    hit(target, ray, at, segment, false, HitJacobian::Evaluate, stats)
}

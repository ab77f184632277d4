//! Non-linear sphere tracing: integrate the pre-image of the world ray in rest
//! space, `dx̂/ds = v̂/|v̂|`, `dt/ds = 1/|v̂|`, `v̂ = J(x̂)⁻¹ω`, where each sphere
//! step of rest arc length `r = f(x̂)` is provably free of surface.

use glam::{DMat3, DVec3};

use super::{
    Closest, HitJacobian, Integrator, MAX_CORRECTION_RATIO, Outcome, Ray, Sample, TraceResult, TraceSettings,
    TraceStats, TraceTarget, hit, hit_epsilon, segment_start,
};
use crate::deform::{Deformation, is_folded};
use crate::math::{sigma_max_bound, solve};

/// The ODE's right-hand side at a point: unit rest direction and `dt/ds`.
#[derive(Clone, Copy)]
struct Slope {
    dir: DVec3,
    dt: f64,
}

/// `v̂ = J⁻¹ω`; `None` where `J` folds.
fn slope(j: &DMat3, omega: DVec3, fold_det: f64) -> Option<Slope> {
    if is_folded(j, fold_det) {
        return None;
    }
    let v = solve(j, omega)?;
    let len = v.length();
    (len > 0.0 && len.is_finite()).then(|| Slope { dir: v / len, dt: 1.0 / len })
}

/// How integrating one sphere step ended.
enum Advance {
    /// At `(x̂, t)`, with `J(x̂)` where the last substep's evaluation was at
    /// `x̂` itself (BS23 evaluates its last stage at the accepted point: the
    /// next sphere step reuses it, "first same as last").
    Done(DVec3, f64, Option<DMat3>),
    FoldOver,
    Budget,
}

/// The tracer state between sphere steps.
struct Tracer<'a> {
    target: &'a TraceTarget<'a>,
    ray: &'a Ray,
    settings: &'a TraceSettings,
    stats: TraceStats,
    /// The last accepted substep size, reused by the next sphere step.
    h: Option<f64>,
}

impl Tracer<'_> {
    /// Counts one more substep; false where the budget is spent.
    fn count_substep(&mut self) -> bool {
        if self.stats.substeps >= self.settings.max_substeps {
            return false;
        }
        self.stats.substeps += 1;
        true
    }

    fn eval_slope(&mut self, x: DVec3) -> Option<Slope> {
        self.eval_slope_and_jacobian(x).0
    }

    fn eval_slope_and_jacobian(&mut self, x: DVec3) -> (Option<Slope>, DMat3) {
        let j = self.target.deformation.jacobian(x);
        self.stats.jac_evals += 1;
        (slope(&j, self.ray.dir, self.settings.fold_det), j)
    }

    /// Advances `(x̂, t)` by rest arc length `r` from slope `k1` at `x̂`;
    /// `h_min` is the smallest adaptive substep (see [`Self::bogacki_shampine`]).
    #[allow(clippy::too_many_arguments)]
    fn advance(&mut self, x: DVec3, t: f64, r: f64, k1: Slope, sigma_max: f64, h_min: f64, near: bool) -> Advance {
        if near || self.settings.integrator == Integrator::Euler {
            self.stats.substeps += 1;
            return Advance::Done(x + k1.dir * r, t + k1.dt * r, None);
        }
        if self.settings.integrator == Integrator::Rk4 {
            self.stats.substeps += 1;
            let h = r;
            let Some(k2) = self.eval_slope(x + k1.dir * (h / 2.0)) else { return Advance::FoldOver };
            let Some(k3) = self.eval_slope(x + k2.dir * (h / 2.0)) else { return Advance::FoldOver };
            let Some(k4) = self.eval_slope(x + k3.dir * h) else { return Advance::FoldOver };
            let dx = (k1.dir + k2.dir * 2.0 + k3.dir * 2.0 + k4.dir) * (h / 6.0);
            let dt = (k1.dt + 2.0 * k2.dt + 2.0 * k3.dt + k4.dt) * (h / 6.0);
            return Advance::Done(x + dx, t + dt, None);
        }
        if self.settings.integrator == Integrator::PredictorCorrector {
            return self.predictor_corrector(x, t, r, k1, h_min);
        }
        self.bogacki_shampine(x, t, r, k1, sigma_max, h_min)
    }

    /// Euler–Newton substeps over rest length `r`: an Euler step of length `h`
    /// (inside the surface-free ball, its direction a unit vector), then one
    /// Newton step from its end back onto the world ray, to the ray point
    /// nearest `D` there, with `D` and `J` of that one evaluation. The Newton
    /// step is kept where it is small against the ball (its convergence
    /// region: else the substep is halved) and pulled back into the ball where
    /// it leaves it, so the traced polyline stays in the ball. The corrected
    /// point is on the ray up to Newton's quadratic residual, so drift does not
    /// accumulate, and `t` is read off `D` instead of integrated.
    fn predictor_corrector(&mut self, mut x: DVec3, mut t: f64, r: f64, mut k1: Slope, h_min: f64) -> Advance {
        let centre = x;
        let mut remaining = r;
        let mut h = r;
        let mut j_near_x = None;
        while remaining > 1e-12 * r {
            if !self.count_substep() {
                return Advance::Budget;
            }
            h = h.min(remaining);
            let xp = x + k1.dir * h;
            let (p, j) = self.target.deformation.apply_with_jacobian(xp);
            self.stats.jac_evals += 1;
            let Some(k) = slope(&j, self.ray.dir, self.settings.fold_det) else { return Advance::FoldOver };
            let t_star = (p - self.ray.origin).dot(self.ray.dir);
            let dx = solve(&j, p - self.ray.at(t_star)).filter(|dx| dx.is_finite());
            match dx {
                Some(dx) if dx.length() <= MAX_CORRECTION_RATIO * r => {
                    let mut xc = xp - dx;
                    let mut tc = t_star;
                    let from_centre = (xc - centre).length();
                    if from_centre > r {
                        // Back into the ball, along the chord; t by the slope.
                        tc -= (from_centre - r) * k.dt;
                        xc = centre + (xc - centre) * (r / from_centre);
                    }
                    (x, t) = (xc, tc);
                    remaining -= h;
                    h *= 2.0;
                }
                _ if h <= h_min => {
                    // A jump in J: the Euler step across it, with the Newton
                    // step cut to the largest kept, where it stays in the ball.
                    self.stats.forced_steps += 1;
                    (x, t) = (xp, t + k1.dt * h);
                    if let Some(dx) = dx {
                        let cut = dx * (MAX_CORRECTION_RATIO * r / dx.length()).min(1.0);
                        if (xp - cut - centre).length() < r {
                            x = xp - cut;
                        }
                    }
                    remaining -= h;
                }
                _ => {
                    h = (h * 0.5).max(h_min);
                    continue;
                }
            }
            k1 = k;
            j_near_x = Some(j);
        }
        Advance::Done(x, t, j_near_x)
    }

    /// Adaptive BS23 substeps over rest length `r`. A substep is accepted when
    /// its world-space error per world distance, `σ_max|e|/(h·dt/ds)`, is at most
    /// `τ` ([`Ray::error_rate`]: `tolerance·pixel_angle` for perspective rays). The weights are positive and sum to one, so
    /// every stage stays in the surface-free ball.
    ///
    /// Where `J` jumps (a deformer that is only C⁰) the error of a step across
    /// the jump is proportional to the step, so the rate never falls below `τ`
    /// however small the step: a substep of `h_min` (the hit threshold in rest
    /// units) is then accepted anyway, the ray residual it leaves is removed by
    /// one Newton step, kept only inside the surface-free ball, and the pixel is
    /// counted in [`super::TraceStats::forced_steps`] (docs/method.md, "Steps
    /// across a jump in J").
    #[allow(clippy::too_many_arguments)]
    fn bogacki_shampine(
        &mut self,
        mut x: DVec3,
        mut t: f64,
        r: f64,
        mut k1: Slope,
        sigma_max: f64,
        h_min: f64,
    ) -> Advance {
        let tau = self.ray.error_rate(self.settings.tolerance, self.target.sdf.size());
        let centre = x;
        let mut remaining = r;
        let mut h = self.h.unwrap_or(r).min(r).max(h_min.min(r));
        // J at x where the last accepted substep evaluated it there.
        let mut j_at_x = None;
        while remaining > 1e-12 * r {
            if !self.count_substep() {
                return Advance::Budget;
            }
            h = h.min(remaining);
            let Some(k2) = self.eval_slope(x + k1.dir * (0.5 * h)) else { return Advance::FoldOver };
            let Some(k3) = self.eval_slope(x + k2.dir * (0.75 * h)) else { return Advance::FoldOver };
            let xn = x + (k1.dir * (2.0 / 9.0) + k2.dir * (1.0 / 3.0) + k3.dir * (4.0 / 9.0)) * h;
            let tn = t + (k1.dt * (2.0 / 9.0) + k2.dt / 3.0 + k3.dt * (4.0 / 9.0)) * h;
            let (k4, j4) = self.eval_slope_and_jacobian(xn);
            let Some(k4) = k4 else { return Advance::FoldOver };
            let e = (k1.dir * -5.0 + k2.dir * 6.0 + k3.dir * 8.0 + k4.dir * -9.0) * (h / 72.0);
            let world_step = (h * k1.dt).max(1e-300);
            let rate = sigma_max * e.length() / world_step;
            // Local error ∝ h³, so the rate ∝ h²: the exponent is 1/2.
            let factor = if rate > 0.0 { (0.9 * (tau / rate).sqrt()).clamp(0.2, 5.0) } else { 5.0 };
            if rate <= tau {
                x = xn;
                t = tn;
                k1 = k4;
                j_at_x = Some(j4);
                remaining -= h;
                self.h = Some((h * factor).max(h_min));
                h *= factor;
            } else if h <= h_min {
                // A jump in J: step across it and pull the point back onto the ray.
                self.stats.forced_steps += 1;
                (x, t) = (xn, tn);
                k1 = k4;
                remaining -= h;
                let (p, j) = self.target.deformation.apply_with_jacobian(x);
                self.stats.jac_evals += 1;
                j_at_x = Some(j);
                if let Some(dx) = solve(&j, p - self.ray.at(t))
                    && (x - dx - centre).length() < r
                {
                    x -= dx;
                    j_at_x = None;
                }
                self.h = Some(h_min);
            } else {
                h = (h * factor).max(h_min);
            }
        }
        Advance::Done(x, t, j_at_x)
    }
}

pub(super) fn trace(target: &TraceTarget, ray: &Ray, settings: &TraceSettings) -> TraceResult {
    let mut tr = Tracer { target, ray, settings, stats: TraceStats::default(), h: None };
    let mut closest = Closest::default();
    let size = target.sdf.size();
    for (index, seg) in target.hull.segments(ray.origin, ray.dir).iter().enumerate() {
        tr.stats.segments += 1;
        let (mut x, mut t, start_j) = match segment_start(target, ray, seg, settings, &mut tr.stats) {
            Ok(s) => s,
            Err(outcome) => return TraceResult::ended(outcome, tr.stats),
        };
        tr.h = None;
        // J at x: the start's, then where the last sphere step's integration
        // left it.
        let mut known_j: Option<DMat3> = start_j;
        loop {
            if tr.stats.steps >= settings.max_steps {
                return TraceResult::ended(Outcome::BudgetExhausted, tr.stats);
            }
            tr.stats.steps += 1;
            let r = target.sdf.distance(x);
            tr.stats.sdf_evals += 1;
            let (p, j) = match known_j.take() {
                Some(j) => (None, j),
                None => {
                    tr.stats.jac_evals += 1;
                    let (p, j) = target.deformation.apply_with_jacobian(x);
                    (Some(p), j)
                }
            };
            if !r.is_finite() || p.is_some_and(|p| !p.is_finite()) {
                return TraceResult::ended(Outcome::Failed, tr.stats);
            }
            let Some(k1) = slope(&j, ray.dir, settings.fold_det) else {
                return TraceResult::ended(Outcome::FoldOver, tr.stats);
            };
            // A bound of σ_max within 10% (the GPU's too: the
            // closed form's trigonometry costs it more than the rest of a step).
            let sigma_max = sigma_max_bound(&j);
            closest.note(r * sigma_max, t, ray);
            let eps_world = hit_epsilon(ray, t, settings, size);
            let eps = eps_world / sigma_max;
            if r < eps {
                return hit(
                    target,
                    ray,
                    Sample { t, rest: x, distance: r },
                    index as u32,
                    true,
                    HitJacobian::OfStep(j),
                    tr.stats,
                );
            }
            if t > seg.t_exit + eps_world {
                break;
            }
            match tr.advance(x, t, r, k1, sigma_max, eps, r < 3.0 * eps) {
                Advance::Done(xn, tn, j) => {
                    (x, t) = (xn, tn);
                    known_j = j;
                }
                Advance::FoldOver => return TraceResult::ended(Outcome::FoldOver, tr.stats),
                Advance::Budget => return TraceResult::ended(Outcome::BudgetExhausted, tr.stats),
            }
            if settings.newton_corrector {
                let (p, j) = target.deformation.apply_with_jacobian(x);
                tr.stats.jac_evals += 1;
                known_j = None;
                if let Some(dx) = solve(&j, p - ray.at(t)) {
                    x -= dx;
                }
            }
        }
    }
    TraceResult { closest, ..TraceResult::ended(Outcome::Miss, tr.stats) }
}

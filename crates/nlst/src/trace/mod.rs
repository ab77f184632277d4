//! Tracers of deformed SDFs, sharing one ray, settings and statistics type.
//!
//! - [`Method::Nlst`]: non-linear sphere tracing, the method of this crate.
//! - [`Method::Reference`]: the independent ground truth (docs/method.md, section 7): tiny
//!   world-space steps, continuation Newton for `D⁻¹`, bisection. Never uses the ODE.
//! - [`Method::Sphere`]: ordinary sphere tracing of the *undeformed* shape, the
//!   cost floor.
//! - [`Method::Inverse`] / [`Method::Reduced`]: the baselines that march the
//!   straight world ray and evaluate `f(D⁻¹(x))` (step `λ·f`, `λ = 1` or less).

mod inverse;
mod nlst;
mod reference;
mod sphere;

use glam::{DAffine3, DMat3, DVec3};
use serde::{Deserialize, Serialize};

use crate::deform::{
    DeformStack, Deformation, InverseError, InverseSettings, invert, invert_along_with_jacobian, invert_with_jacobian,
    is_folded,
};
use crate::hull::{DeformedHull, Segment};
use crate::math::solve;
use crate::sdf::SdfProgram;

/// A camera ray. The pixel footprint at distance `t` is
/// `pixel_width + t·pixel_angle`: `pixel_angle` is the angle one pixel
/// subtends (perspective), `pixel_width` the pixel's size where the ray starts
/// (orthographic; 0 for perspective rays).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// Origin (the eye, or the pixel on an orthographic camera's plane).
    pub origin: DVec3,
    /// Unit direction.
    pub dir: DVec3,
    /// Radians per pixel.
    pub pixel_angle: f64,
    /// The pixel's width at the origin, in world units.
    pub pixel_width: f64,
}

impl Ray {
    /// A perspective ray: its footprint grows from 0 at the origin.
    pub fn perspective(origin: DVec3, dir: DVec3, pixel_angle: f64) -> Self {
        Ray { origin, dir, pixel_angle, pixel_width: 0.0 }
    }

    /// The pixel footprint at distance `t`.
    pub fn footprint(&self, t: f64) -> f64 {
        self.pixel_width + t * self.pixel_angle
    }

    /// NLST's error per unit of distance, `τ` (docs/method.md, "Error
    /// control"): `tolerance·pixel_angle`, plus for a footprint that does not
    /// grow with distance (orthographic) `tolerance·pixel_width` over the
    /// object's size, so an object-long path keeps within `tolerance` footprints.
    pub fn error_rate(&self, tolerance: f64, object_size: f64) -> f64 {
        (tolerance * (self.pixel_angle + self.pixel_width / object_size.max(1e-9))).max(1e-12)
    }

    /// The point at parameter `t`.
    pub fn at(&self, t: f64) -> DVec3 {
        self.origin + self.dir * t
    }
}

/// Which tracer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Non-linear sphere tracing.
    Nlst,
    /// The independent reference.
    Reference,
    /// Sphere tracing of the undeformed shape (cost floor).
    Sphere,
    /// Inverse-mapping sphere tracing.
    Inverse,
    /// Inverse mapping with the step reduced by [`TraceSettings::step_factor`].
    Reduced,
}

impl Method {
    /// Every method.
    pub const ALL: [Method; 5] = [Method::Nlst, Method::Reference, Method::Sphere, Method::Inverse, Method::Reduced];

    /// The lower-case name used by the CLI and in files.
    pub fn name(self) -> &'static str {
        match self {
            Method::Nlst => "nlst",
            Method::Reference => "reference",
            Method::Sphere => "sphere",
            Method::Inverse => "inverse",
            Method::Reduced => "reduced",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Method::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| {
            format!("unknown method `{s}`; expected one of: {}", Method::ALL.map(|m| m.name()).join(", "))
        })
    }
}

/// The ODE integrator NLST uses inside each sphere step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Integrator {
    /// One explicit Euler step per sphere step; no error control.
    Euler,
    /// Bogacki–Shampine 3(2) substeps with embedded error control (FSAL),
    /// the drift per distance bounded by `tolerance`.
    BogackiShampine,
    /// One classical Runge–Kutta step per sphere step; no error control.
    Rk4,
    /// Euler predictor, Newton corrector: each substep is one Euler step
    /// followed by one Newton step back onto the world ray, one evaluation of
    /// `D` and `J` per substep (docs/method.md, "Predictor–corrector"). The
    /// default, and what the GPU tracer runs.
    #[default]
    PredictorCorrector,
}

/// The largest Newton correction the predictor–corrector keeps, over the
/// length of its substep: past it, the one Newton step is outside its region
/// of quadratic convergence, and the substep is halved (docs/method.md,
/// "Predictor–corrector").
pub const MAX_CORRECTION_RATIO: f64 = 0.25;

/// Tracer controls.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TraceSettings {
    /// NLST error control of [`Integrator::BogackiShampine`]: the allowed
    /// world-space drift of the traced curve per unit of world distance, in
    /// pixel footprints (`τ = tolerance·pixel_angle`). The predictor–corrector
    /// removes the drift at every substep and does not read it.
    pub tolerance: f64,
    /// Hit when the distance falls below this fraction of the pixel footprint.
    pub hit_fraction: f64,
    /// Sphere steps per ray, all segments together.
    pub max_steps: u32,
    /// Integration substeps per ray (NLST).
    pub max_substeps: u32,
    /// `det J` at or below this stops the ray as a fold-over.
    pub fold_det: f64,
    /// NLST's integrator.
    pub integrator: Integrator,
    /// NLST: after each sphere step, one Newton step pulling `x̂` back onto the
    /// world ray (`x̂ ← x̂ − J⁻¹(D(x̂) − (o + tω))`).
    pub newton_corrector: bool,
    /// The reduced-step baseline's step factor `λ < 1`.
    pub step_factor: f64,
    /// The reference's world step, as a fraction of the object size.
    pub reference_step: f64,
}

impl Default for TraceSettings {
    fn default() -> Self {
        TraceSettings {
            tolerance: 0.1,
            hit_fraction: 0.02,
            max_steps: 512,
            max_substeps: 4096,
            fold_det: crate::deform::DEFAULT_FOLD_DET,
            integrator: Integrator::PredictorCorrector,
            newton_corrector: false,
            step_factor: 0.5,
            reference_step: 1.0 / 1000.0,
        }
    }
}

impl TraceSettings {
    /// Checks every field; the error names it.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("trace.{name} must be a finite number > 0, got {v}"))
            }
        };
        positive("tolerance", self.tolerance)?;
        positive("hit_fraction", self.hit_fraction)?;
        positive("reference_step", self.reference_step)?;
        if !(MIN_REFERENCE_STEP..=0.1).contains(&self.reference_step) {
            return Err(format!(
                "trace.reference_step must be in [{MIN_REFERENCE_STEP}, 0.1] of the object size, got {}",
                self.reference_step
            ));
        }
        if self.max_steps > MAX_STEPS || self.max_substeps > MAX_SUBSTEPS {
            return Err(format!(
                "trace.max_steps must be at most {MAX_STEPS} and trace.max_substeps at most {MAX_SUBSTEPS}, got {} and {}",
                self.max_steps, self.max_substeps
            ));
        }
        if !(self.step_factor.is_finite() && self.step_factor > 0.0 && self.step_factor <= 1.0) {
            return Err(format!("trace.step_factor must be in (0, 1], got {}", self.step_factor));
        }
        if !self.fold_det.is_finite() {
            return Err(format!("trace.fold_det must be finite, got {}", self.fold_det));
        }
        if self.max_steps == 0 || self.max_substeps == 0 {
            return Err("trace.max_steps and trace.max_substeps must be at least 1".to_string());
        }
        Ok(())
    }
}

/// The finest reference step accepted, as a fraction of the object size.
pub const MIN_REFERENCE_STEP: f64 = 1e-6;

/// Most samples the reference takes per ray (march steps, sliver checks and
/// bisections together) before it reports [`Outcome::BudgetExhausted`].
pub const MAX_REFERENCE_SAMPLES: u32 = 1 << 24;

/// Most sphere steps per ray accepted in [`TraceSettings::max_steps`].
pub const MAX_STEPS: u32 = 1 << 16;

/// Most substeps per ray accepted in [`TraceSettings::max_substeps`].
pub const MAX_SUBSTEPS: u32 = 1 << 20;

/// How a ray ended.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum Outcome {
    /// It left every hull segment without a hit.
    #[default]
    Miss = 0,
    /// It found the surface.
    Hit = 1,
    /// It met `det J ≤ fold_det`: the deformation is not locally invertible.
    FoldOver = 2,
    /// It ran out of steps.
    BudgetExhausted = 3,
    /// A Newton solve (start point or inverse map) did not converge.
    Failed = 4,
}

/// Work done and accuracy reached by one ray.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TraceStats {
    /// Sphere steps (one SDF evaluation each) or march steps.
    pub steps: u32,
    /// Integration substeps (NLST).
    pub substeps: u32,
    /// SDF evaluations, normals' four included.
    pub sdf_evals: u32,
    /// Evaluations of `D` with its Jacobian.
    pub jac_evals: u32,
    /// Hull segments entered.
    pub segments: u32,
    /// NLST substeps accepted at the smallest step although their error rate
    /// exceeded the tolerance: steps across a jump in `J` (a C⁰ deformer).
    pub forced_steps: u32,
    /// `|D(x̂) − (o + tω)|` at the end, in world units.
    pub residual: f64,
}

impl TraceStats {
    /// Adds another ray's work (the residual keeps the larger).
    pub fn accumulate(&mut self, o: &TraceStats) {
        self.steps += o.steps;
        self.substeps += o.substeps;
        self.sdf_evals += o.sdf_evals;
        self.jac_evals += o.jac_evals;
        self.segments += o.segments;
        self.forced_steps += o.forced_steps;
        self.residual = self.residual.max(o.residual);
    }
}

/// The result of tracing one ray.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TraceResult {
    /// How it ended.
    pub outcome: Outcome,
    /// Ray parameter (world distance from the origin) of the hit.
    pub t: f64,
    /// Unit world-space normal at the hit.
    pub normal: DVec3,
    /// Rest-space hit point.
    pub rest: DVec3,
    /// The hull segment (0-based) the hit was found in.
    pub segment: u32,
    /// The work done.
    pub stats: TraceStats,
    /// Where the ray passed closest to the surface (sphere tracing and NLST;
    /// the composite's silhouette coverage on misses).
    pub closest: Closest,
}

impl TraceResult {
    fn ended(outcome: Outcome, stats: TraceStats) -> Self {
        TraceResult { outcome, stats, ..Default::default() }
    }

    /// A miss that passed within a pixel footprint of the surface: a
    /// silhouette's fringe, partly covered (docs/design.md, "Silhouettes").
    pub fn is_fringe(&self) -> bool {
        self.outcome == Outcome::Miss && self.closest.footprints < 1.0
    }
}

/// A ray's closest approach to the surface over its sphere steps: the
/// smallest distance bound there, in pixel footprints at that distance, and
/// the ray parameter where it was.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Closest {
    /// Distance in footprints (`∞` before any step).
    pub footprints: f64,
    /// Ray parameter (world distance from the origin).
    pub t: f64,
}

impl Default for Closest {
    fn default() -> Self {
        Closest { footprints: f64::INFINITY, t: 0.0 }
    }
}

impl Closest {
    /// A sphere step's distance bound `distance` at ray parameter `t`.
    pub fn note(&mut self, distance: f64, t: f64, ray: &Ray) {
        let q = distance / ray.footprint(t).max(1e-30);
        if q < self.footprints {
            *self = Closest { footprints: q, t };
        }
    }
}

/// What is traced: a compiled shape, its deformation, and the hulls.
#[derive(Clone, Copy)]
pub struct TraceTarget<'a> {
    /// The rest-space SDF.
    pub sdf: &'a SdfProgram,
    /// The forward deformation.
    pub deformation: &'a DeformStack,
    /// The deformed hull (start points for NLST and the inverse baselines).
    pub hull: &'a DeformedHull,
    /// The undeformed hull (start points for [`Method::Sphere`]).
    pub rest_hull: &'a DeformedHull,
}

/// Traces one ray with `method`.
pub fn trace(target: &TraceTarget, ray: &Ray, method: Method, settings: &TraceSettings) -> TraceResult {
    if !ray.origin.is_finite() || !ray.dir.is_finite() || ray.dir.length_squared() < 1e-24 {
        return TraceResult::ended(Outcome::Failed, TraceStats::default());
    }
    let ray = Ray {
        dir: ray.dir.normalize(),
        pixel_angle: ray.pixel_angle.max(0.0),
        pixel_width: ray.pixel_width.max(0.0),
        ..*ray
    };
    match method {
        Method::Nlst => nlst::trace(target, &ray, settings),
        Method::Reference => reference::trace(target, &ray, settings),
        Method::Sphere => sphere::trace(target, &ray, settings),
        Method::Inverse => inverse::trace(target, &ray, settings, 1.0),
        Method::Reduced => inverse::trace(target, &ray, settings, settings.step_factor),
    }
}

/// Where an object stands: an affine map from its space (where the shape,
/// deformers and hull live) to the world. It is applied to each ray rather than
/// made a layer of the deformation, so moving an object changes no hull: the
/// ray goes into object space, the hit and normal come back (docs/design.md).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Object space to world space.
    pub world_from_object: DAffine3,
}

impl Placement {
    /// The object at the origin.
    pub const IDENTITY: Placement = Placement { world_from_object: DAffine3::IDENTITY };

    /// The ray in object space, and the object length of one world unit along
    /// it; `None` when the map is singular or not finite.
    pub fn ray_to_object(&self, ray: &Ray) -> Option<(Ray, f64)> {
        let m = self.world_from_object;
        let det = m.matrix3.determinant();
        if !(det.is_finite() && det.abs() > 1e-300 && m.translation.is_finite()) {
            return None;
        }
        let inv = m.inverse();
        let d = inv.transform_vector3(ray.dir);
        let scale = d.length();
        (scale > 0.0 && scale.is_finite()).then(|| {
            // Lengths along the ray scale by `scale`; angles do not.
            let origin = inv.transform_point3(ray.origin);
            (Ray { origin, dir: d / scale, pixel_angle: ray.pixel_angle, pixel_width: ray.pixel_width * scale }, scale)
        })
    }

    /// An object-space result in the world: `t` in world units, the normal by
    /// the inverse transpose.
    pub fn result_to_world(&self, mut r: TraceResult, scale: f64) -> TraceResult {
        r.closest.t /= scale;
        if r.outcome == Outcome::Hit {
            r.t /= scale;
            r.normal = world_normal(r.normal, &self.world_from_object.matrix3);
            r.stats.residual /= scale;
        }
        r
    }
}

/// Traces one world ray against an object placed by `placement`.
pub fn trace_placed(
    target: &TraceTarget,
    placement: &Placement,
    ray: &Ray,
    method: Method,
    settings: &TraceSettings,
) -> TraceResult {
    if !ray.origin.is_finite() || !ray.dir.is_finite() || ray.dir.length_squared() < 1e-24 {
        return TraceResult::ended(Outcome::Failed, TraceStats::default());
    }
    let world = Ray { dir: ray.dir.normalize(), ..*ray };
    match placement.ray_to_object(&world) {
        Some((object_ray, scale)) => placement.result_to_world(trace(target, &object_ray, method, settings), scale),
        None => TraceResult::ended(Outcome::Failed, TraceStats::default()),
    }
}

/// The world-space hit threshold at distance `t`: a fraction of the pixel
/// footprint, never below a tiny fraction of the object (`t → 0`).
fn hit_epsilon(ray: &Ray, t: f64, settings: &TraceSettings, size: f64) -> f64 {
    (settings.hit_fraction * ray.footprint(t)).max(1e-7 * size.max(1e-9))
}

/// World normal `n ∝ J⁻ᵀ ∇f(x̂)` from the rest gradient `g`.
fn world_normal(g: DVec3, j: &DMat3) -> DVec3 {
    solve(&j.transpose(), g).map_or(DVec3::ZERO, |n| n.normalize_or_zero())
}

/// The longest hit refinement, in multiples of the distance left.
const MAX_REFINE: f64 = 16.0;

/// The start's Newton tolerance at a segment's entry for the integrators
/// without a corrector (Euler, RK4, Bogacki–Shampine; the GPU has none), in
/// hit thresholds there (`segment_start`).
pub const START_TOLERANCE_OF_HIT: f64 = 0.01;

/// The predictor–corrector's start at a segment's entry is the hull's rest
/// point moved by one Newton step, cut to this fraction of the hull's margin
/// δ ([`crate::hull::DeformedHull::margin`]; `entry_start`, the GPU's too):
/// the rest hull keeps its points about half the margin or more from the
/// surface, so the start stays in the surface-free ball about the rest point
/// (docs/method.md, section 5).
pub const START_STEP_OF_MARGIN: f64 = 0.5;

/// A point of the traced ray: ray parameter, rest-space pre-image, SDF there.
#[derive(Clone, Copy, Debug)]
struct Sample {
    t: f64,
    rest: DVec3,
    distance: f64,
}

/// What a tracer knows of `J` where it found its hit.
enum HitJacobian {
    /// Nothing: `D` and `J` are evaluated at the sample and again at the
    /// refined point (the inverse-mapping baselines and the reference).
    Evaluate,
    /// The `J` of the sphere step that found the hit, at the sample or at
    /// the substep's end beside it (NLST): the refinement's slope and the
    /// normal take it, and `D` is not evaluated for the hit (the refinement
    /// moves the point by at most [`MAX_REFINE`] times a distance below the
    /// hit threshold, less than a pixel; docs/method.md, section 4).
    OfStep(DMat3),
}

/// A finished hit at `at` (distance `r` left): one Newton step
/// along the traced curve onto the surface (the gradient is needed for the
/// normal anyway, so it costs no SDF evaluation), then normal and residual.
/// The step only moves forward, by at most [`MAX_REFINE`]`·r`: it removes the
/// `ε/cos θ` depth error of stopping short at grazing angles.
fn hit(
    target: &TraceTarget,
    ray: &Ray,
    at: Sample,
    segment: u32,
    refine: bool,
    known: HitJacobian,
    mut stats: TraceStats,
) -> TraceResult {
    let Sample { mut t, rest: mut x, distance: r } = at;
    let g = target.sdf.gradient(x, target.sdf.gradient_step());
    stats.sdf_evals += 4;
    let evaluate = matches!(known, HitJacobian::Evaluate);
    let (mut p, mut j) = match known {
        HitJacobian::OfStep(j) => (None, j),
        HitJacobian::Evaluate => {
            stats.jac_evals += 1;
            let (p, j) = target.deformation.apply_with_jacobian(x);
            (Some(p), j)
        }
    };
    if refine
        && r > 0.0
        && let Some(v) = solve(&j, ray.dir)
    {
        let (len, slope) = (v.length(), g.dot(v.normalize_or_zero()));
        if slope < -0.05 * g.length() && len > 0.0 {
            let ds = (r / -slope).min(MAX_REFINE * r);
            x += v / len * ds;
            t += ds / len;
            if evaluate {
                let (pr, jr) = target.deformation.apply_with_jacobian(x);
                (p, j) = (Some(pr), jr);
                stats.jac_evals += 1;
            }
        }
    }
    // The ray residual is a measurement: where the tracer did not evaluate D
    // at the final point, it is evaluated here, not counted as the tracer's
    // work (the GPU, which reports no residual, skips it).
    stats.residual = (p.unwrap_or_else(|| target.deformation.apply(x)) - ray.at(t)).length();
    TraceResult { outcome: Outcome::Hit, t, normal: world_normal(g, &j), rest: x, segment, stats, ..Default::default() }
}

/// Rest-space start of a hull segment: for the predictor–corrector, the
/// interpolated entry moved by one Newton step on `D(x̂) = o + t₀ω`
/// ([`entry_start`]); for the other integrators, refined by up to three;
/// for a ray starting inside the hull, `D⁻¹(o)` by continuation from the
/// segment's exit. Also `J` at the start (at the rest point for
/// [`entry_start`]), which NLST's first sphere step takes, evaluating no
/// more (docs/method.md, section 5).
fn segment_start(
    target: &TraceTarget,
    ray: &Ray,
    seg: &Segment,
    settings: &TraceSettings,
    stats: &mut TraceStats,
) -> Result<(DVec3, f64, Option<DMat3>), Outcome> {
    let d = target.deformation;
    let size = target.sdf.size();
    if seg.starts_inside {
        let inv = InverseSettings { tolerance: 1e-9 * size.max(1.0), max_iterations: 32, fold_det: settings.fold_det };
        return invert_along_with_jacobian(
            d,
            ray.at(seg.t_exit),
            seg.rest_exit,
            ray.origin,
            16,
            &inv,
            &mut stats.jac_evals,
        )
        .map(|(x, j)| (x, 0.0, Some(j)))
        .map_err(inverse_outcome);
    }
    if settings.integrator == Integrator::PredictorCorrector {
        let (x, j) = entry_start(
            d,
            ray.at(seg.t_enter),
            seg.rest_guess,
            START_STEP_OF_MARGIN * target.hull.margin,
            settings.fold_det,
            &mut stats.jac_evals,
        )?;
        return Ok((x, seg.t_enter, Some(j)));
    }
    // The integrators without a corrector (Euler, RK4, Bogacki–Shampine)
    // would trace the pre-image of a ray beside this one: a few Newton steps
    // take the start to within a hundredth of the hit threshold (the tracer
    // resolves nothing finer); the hull lies outside the surface, so the
    // start is never past it.
    let tolerance = (START_TOLERANCE_OF_HIT * hit_epsilon(ray, seg.t_enter, settings, size)).max(1e-12 * size.max(1.0));
    let refine = InverseSettings { tolerance, max_iterations: 3, fold_det: settings.fold_det };
    let (solved, j) = invert_with_jacobian(d, ray.at(seg.t_enter), seg.rest_guess, &refine, &mut stats.jac_evals);
    let x = match solved {
        Ok(x) | Err(InverseError::NotConverged { last: x, .. }) => x,
        Err(e) => return Err(inverse_outcome(e)),
    };
    Ok((x, seg.t_enter, j))
}

/// The predictor–corrector's start at an entry `goal`: one evaluation of
/// `D` at the hull's rest point `guess` (added to `jac_evals`), and the
/// start one Newton step from it, `guess − J⁻¹(D(guess) − goal)`, the step
/// cut to `max_step`; `J` at `guess`, which the first sphere step takes.
/// Not evaluated again: the start is off the ray's pre-image by the step's
/// second-order error, well inside the first sphere step's ball, whose
/// corrector brings the curve onto the ray (docs/method.md, section 5).
pub fn entry_start(
    d: &impl Deformation,
    goal: DVec3,
    guess: DVec3,
    max_step: f64,
    fold_det: f64,
    jac_evals: &mut u32,
) -> Result<(DVec3, DMat3), Outcome> {
    if !goal.is_finite() || !guess.is_finite() {
        return Err(Outcome::Failed);
    }
    let (p, j) = d.apply_with_jacobian(guess);
    *jac_evals += 1;
    if !p.is_finite() {
        return Err(Outcome::Failed);
    }
    if is_folded(&j, fold_det) {
        return Err(Outcome::FoldOver);
    }
    let Some(step) = solve(&j, p - goal) else { return Err(Outcome::FoldOver) };
    let len = step.length();
    let cut = if len > max_step { step * (max_step / len) } else { step };
    Ok((guess - cut, j))
}

/// A failed inversion as a pixel outcome: fold-overs are flagged as such.
fn inverse_outcome(e: InverseError) -> Outcome {
    if e == InverseError::Folded { Outcome::FoldOver } else { Outcome::Failed }
}

/// Continuation Newton for the inverse-mapping baselines and the reference.
fn follow(
    d: &DeformStack,
    target_point: DVec3,
    guess: DVec3,
    tolerance: f64,
    settings: &TraceSettings,
    stats: &mut TraceStats,
) -> Result<(DVec3, DMat3), Outcome> {
    let inv = InverseSettings { tolerance, max_iterations: 32, fold_det: settings.fold_det };
    let x = invert(d, target_point, guess, &inv, &mut stats.jac_evals).map_err(inverse_outcome)?;
    let j = d.jacobian(x);
    stats.jac_evals += 1;
    Ok((x, j))
}

//! Global tracer settings.

use bevy::prelude::*;
use nlst::trace::TraceSettings;

/// Which tracer draws SDF objects.
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NlstMethod {
    /// Non-linear sphere tracing of the deformed shape.
    #[default]
    Nlst,
    /// The shape without its deformers (only its transform): the cost floor
    /// for comparisons. It runs the same tracer, whose curved rays are straight
    /// lines under an affine map.
    Undeformed,
    /// Baseline: inverse-mapping sphere tracing (straight world rays, `D⁻¹`
    /// by Newton at every step). Overshoots where the deformation compresses.
    Inverse,
    /// Baseline: inverse mapping with steps shortened by
    /// [`NlstSettings::step_factor`].
    Reduced,
}

impl NlstMethod {
    /// The core's tracer.
    pub fn core(self) -> nlst::trace::Method {
        use nlst::trace::Method;
        match self {
            NlstMethod::Nlst | NlstMethod::Undeformed => Method::Nlst,
            NlstMethod::Inverse => Method::Inverse,
            NlstMethod::Reduced => Method::Reduced,
        }
    }
}

/// What the composite shows.
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NlstDebugView {
    /// Lit colour.
    #[default]
    None,
    /// World normals as colour.
    Normals,
    /// Steps per pixel as a heat map (blue few, red at the budget).
    Steps,
    /// Fold-over (red) and budget-exhausted (blue) pixels over the lit image,
    /// and, in orange, hits where NLST stepped across a jump in `J` (a forced
    /// substep: the deformation is only C⁰ there).
    Flags,
    /// SDF objects over everything else, ignoring depth (an x-ray view).
    OnTop,
}

/// Settings of every SDF object's tracing.
#[derive(Resource, Reflect, Clone, Debug, PartialEq)]
#[reflect(Resource, Default)]
pub struct NlstSettings {
    /// The tracer.
    pub method: NlstMethod,
    /// Hit threshold, in pixel footprints.
    pub hit_fraction: f32,
    /// Sphere steps per ray.
    pub max_steps: u32,
    /// Integration substeps per ray.
    pub max_substeps: u32,
    /// `det J` at or below this is a fold-over.
    pub fold_det: f32,
    /// The step factor `λ` in (0, 1] of [`NlstMethod::Reduced`].
    pub step_factor: f32,
    /// What the composite shows.
    pub debug_view: NlstDebugView,
    /// Multiplies every hull's [`crate::components::DeformationHull::cells`]:
    /// above 1 finer hulls (tighter start points, more triangles), below 1 coarser.
    pub hull_detail: f32,
    /// Trace each SDF program with a tracer generated for its structure (the
    /// program written out as straight-line WGSL), drawing with the generic
    /// interpreter until that compiles. Off: the interpreter only (one
    /// pipeline per deformer set, less shader compilation).
    pub specialise_programs: bool,
    /// How many programs (all sets of deformer kinds together) get their own
    /// tracer; later ones are traced by the interpreter. Pipelines are kept
    /// for the app's lifetime, so this bounds what a program that changes
    /// every frame (a sculpted shape) can make the renderer compile.
    pub max_specialised_programs: usize,
    /// Take NLST's first segment per pixel from the deformed hull rasterised
    /// from the camera (two depth-tested passes of its triangles) instead
    /// of walking its BVH per pixel: the same segments, about 40% less trace
    /// time on the test scenes (docs/design.md, "Start points"). Perspective
    /// and orthographic views alike.
    pub rasterise_starts: bool,
    /// Objects estimated to cover fewer pixels than this (the screen
    /// rectangle of their culling bounds, clipped to the view) walk the BVH
    /// even with [`Self::rasterise_starts`]: the raster's cost per object
    /// (two render passes and a trace pass of its own, about 0.04 ms of CPU)
    /// outweighs the walk over a few pixels. Only speed depends on it: both
    /// ways give the same segments.
    pub rasterise_starts_min_pixels: u32,
    /// Trace SDF objects into Bevy's shadow maps (directional cascades, point
    /// light cube faces, spot lights), so they cast shadows as meshes do;
    /// objects with `NotShadowCaster` never do. Off: no SDF object casts.
    pub cast_shadows: bool,
    /// Write SDF objects into a camera's depth, normal and motion-vector
    /// prepasses where it has them (`DepthPrepass`, `NormalPrepass`,
    /// `MotionVectorPrepass`), so SSAO, contact shadows, depth of field and
    /// TAA see them. Off: those effects ignore SDF objects.
    pub write_prepasses: bool,
    /// Count per SDF object what its pixels cost on the GPU (pixels held and
    /// hit, SDF and Jacobian evaluations, fold-overs) into its
    /// [`crate::render::NlstObjectStats`]: one small pass per camera view and
    /// a read back. The inspector turns it on.
    pub object_stats: bool,
    /// Mesh shapes new to the scene, choose a new object's first triangles
    /// for its layers, and choose a settled object's triangles for its pose
    /// ([`crate::SETTLE_FRAMES`]), on Bevy's async compute task pool: 1 to 5
    /// ms of CPU each that would otherwise fall in one frame. A new shape's
    /// objects, and a new object, are drawn once built, a frame or a few later;
    /// a shape already drawn that changes (a sculpt, a reload), and an
    /// object drawn whose set of layers changes, are built again in that
    /// frame. Off: everything in the frame that needs it, so that every
    /// frame is the same from run to run (tests, offline renders).
    pub build_hulls_in_background: bool,
}

impl Default for NlstSettings {
    fn default() -> Self {
        let t = TraceSettings::default();
        NlstSettings {
            method: NlstMethod::Nlst,
            hit_fraction: t.hit_fraction as f32,
            max_steps: t.max_steps,
            max_substeps: t.max_substeps,
            fold_det: t.fold_det as f32,
            step_factor: t.step_factor as f32,
            debug_view: NlstDebugView::None,
            hull_detail: 1.0,
            specialise_programs: true,
            max_specialised_programs: 64,
            rasterise_starts: true,
            rasterise_starts_min_pixels: 4096,
            cast_shadows: true,
            write_prepasses: true,
            object_stats: false,
            build_hulls_in_background: true,
        }
    }
}

impl NlstSettings {
    /// The core's settings with these values; non-finite or out-of-range values
    /// fall back to the defaults (with a warning from the caller).
    pub fn trace_settings(&self) -> Result<TraceSettings, String> {
        let t = TraceSettings {
            hit_fraction: self.hit_fraction as f64,
            max_steps: self.max_steps,
            max_substeps: self.max_substeps,
            fold_det: self.fold_det as f64,
            step_factor: self.step_factor as f64,
            ..TraceSettings::default()
        };
        t.validate().map(|_| t)
    }
}

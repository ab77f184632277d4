//! Cameras, whole-frame renders in parallel, and error metrics between frames.

mod camera;
mod metrics;

pub use camera::Camera;
#[cfg(feature = "bench")]
pub(crate) use metrics::percentile;
pub use metrics::{ErrorMetrics, FrameImage, compare};

use std::time::{Duration, Instant};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::trace::{
    Method, Outcome, Placement, Ray, TraceResult, TraceSettings, TraceStats, TraceTarget, trace, trace_placed,
};

/// One traced frame: a result per pixel, row-major from the top-left.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Per pixel: outcome, depth `t`, normal, work.
    pub pixels: Vec<TraceResult>,
    /// The tracer's name (a [`Method::name`], or e.g. `mesh_256`).
    pub method: String,
    /// Wall time of the render.
    pub elapsed: Duration,
}

/// Totals and per-pixel means of a frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameSummary {
    /// Pixels in the frame.
    pub pixels: usize,
    /// Pixels that hit.
    pub hits: usize,
    /// Pixels that missed.
    pub misses: usize,
    /// Pixels stopped by a fold-over (flagged).
    pub fold_overs: usize,
    /// Pixels that ran out of steps (flagged).
    pub budget_exhausted: usize,
    /// Pixels whose Newton solve failed (flagged).
    pub failed: usize,
    /// Pixels where NLST stepped across a jump in `J` with a forced substep
    /// (flagged; the image there is still within the bound).
    #[serde(default)]
    pub forced: usize,
    /// Sphere or march steps per pixel of the frame.
    pub steps_per_px: f64,
    /// Integration substeps per pixel.
    pub substeps_per_px: f64,
    /// SDF evaluations per pixel.
    pub sdf_evals_per_px: f64,
    /// Jacobian evaluations per pixel.
    pub jac_evals_per_px: f64,
    /// Most steps any pixel took.
    pub max_steps: u32,
    /// Mean ray residual `|D(x̂) − (o + tω)|` over hits, world units.
    pub residual_mean: f64,
    /// Largest ray residual over hits.
    pub residual_max: f64,
    /// Pixels hit in a second or later hull segment (re-entry).
    pub reentry_hits: usize,
    /// Wall time in milliseconds.
    pub cpu_ms: f64,
}

impl Frame {
    /// Renders `target` seen by `camera` at `width × height` with `method`, rows in
    /// parallel. A zero-size frame is empty.
    pub fn render(
        target: &TraceTarget,
        camera: &Camera,
        width: u32,
        height: u32,
        method: Method,
        settings: &TraceSettings,
    ) -> Frame {
        Frame::render_each(camera, width, height, method.name(), |ray| trace(target, ray, method, settings))
    }

    /// Renders `target` placed in the world by `placement` (rays moved into the
    /// object's space, as the GPU does).
    pub fn render_placed(
        target: &TraceTarget,
        placement: &Placement,
        camera: &Camera,
        width: u32,
        height: u32,
        method: Method,
        settings: &TraceSettings,
    ) -> Frame {
        Frame::render_each(camera, width, height, method.name(), |ray| {
            trace_placed(target, placement, ray, method, settings)
        })
    }

    /// Renders with any per-ray tracer (e.g. a mesh's), rows in parallel.
    pub fn render_each(
        camera: &Camera,
        width: u32,
        height: u32,
        name: &str,
        tracer: impl Fn(&Ray) -> TraceResult + Sync,
    ) -> Frame {
        let start = Instant::now();
        let pixels: Vec<TraceResult> = (0..height)
            .into_par_iter()
            .flat_map_iter(|y| (0..width).map(move |x| (x, y)))
            .map(|(x, y)| tracer(&camera.ray(x, y, width, height)))
            .collect();
        Frame { width, height, pixels, method: name.to_string(), elapsed: start.elapsed() }
    }

    /// Totals and means.
    pub fn summary(&self) -> FrameSummary {
        let n = self.pixels.len().max(1) as f64;
        let mut total = TraceStats::default();
        let mut s =
            FrameSummary { pixels: self.pixels.len(), cpu_ms: self.elapsed.as_secs_f64() * 1e3, ..Default::default() };
        let mut residual_sum = 0.0;
        for p in &self.pixels {
            total.accumulate(&p.stats);
            s.max_steps = s.max_steps.max(p.stats.steps);
            s.forced += usize::from(p.stats.forced_steps > 0);
            match p.outcome {
                Outcome::Hit => {
                    s.hits += 1;
                    residual_sum += p.stats.residual;
                    s.residual_max = s.residual_max.max(p.stats.residual);
                    if p.segment > 0 {
                        s.reentry_hits += 1;
                    }
                }
                Outcome::Miss => s.misses += 1,
                Outcome::FoldOver => s.fold_overs += 1,
                Outcome::BudgetExhausted => s.budget_exhausted += 1,
                Outcome::Failed => s.failed += 1,
            }
        }
        s.steps_per_px = total.steps as f64 / n;
        s.substeps_per_px = total.substeps as f64 / n;
        s.sdf_evals_per_px = total.sdf_evals as f64 / n;
        s.jac_evals_per_px = total.jac_evals as f64 / n;
        s.residual_mean = if s.hits > 0 { residual_sum / s.hits as f64 } else { 0.0 };
        s
    }

    /// Depth and normals, the part that error metrics compare.
    pub fn image(&self) -> FrameImage {
        FrameImage {
            width: self.width,
            height: self.height,
            depth: self.pixels.iter().map(|p| if p.outcome == Outcome::Hit { p.t } else { f64::NAN }).collect(),
            normal: self.pixels.iter().map(|p| p.normal).collect(),
        }
    }
}

//! CPU time of the plugin's render-world systems, and what they traced, carried
//! to the main world's [`crate::NlstDiagnostics`] (benchmarks and inspectors
//! read it there).

use std::sync::{Arc, Mutex};
use std::time::Instant;

use bevy::prelude::*;

/// Shared by both worlds: this render frame so far, and the last whole one.
#[derive(Resource, Clone, Default)]
pub(crate) struct RenderCpuTime(Arc<Mutex<[RenderFrame; 2]>>);

/// One render frame's figures.
#[derive(Clone, Copy, Default)]
pub(crate) struct RenderFrame {
    /// CPU time of the plugin's systems, ms.
    pub cpu_ms: f64,
    /// Object traces queued (each object in each view that sees it).
    pub traces: usize,
    /// Of these, the traces that ran their object's specialised tracer.
    pub specialised_traces: usize,
    /// Of these, the traces whose start points came from the rasterised hull.
    pub rasterised_traces: usize,
    /// Object traces queued into shadow maps (each casting object once per
    /// shadow view: a directional light's cascade, a point light's cube face,
    /// a spot light).
    pub shadow_traces: usize,
    /// GPU buffers the plugin holds, and their bytes (objects and views).
    pub gpu_buffers: usize,
    /// Bytes of [`Self::gpu_buffers`].
    pub gpu_bytes: u64,
    /// Bytes written into those buffers this frame.
    pub uploaded_bytes: u64,
    /// Views' bind groups made this frame (the rest were kept).
    pub bind_groups_made: usize,
    /// Render pipelines still compiling.
    pub pipelines_compiling: usize,
    /// Times the program arena's buffers have been made.
    pub program_arena_builds: u64,
}

/// Adds the time until it is dropped to the render frame's total.
pub(crate) struct Timed<'a>(&'a RenderCpuTime, Instant);

impl Drop for Timed<'_> {
    fn drop(&mut self) {
        let ms = self.1.elapsed().as_secs_f64() * 1e3;
        self.0.0.lock().unwrap_or_else(|e| e.into_inner())[0].cpu_ms += ms;
    }
}

impl RenderCpuTime {
    /// Times the caller's scope.
    pub fn scope(&self) -> Timed<'_> {
        Timed(self, Instant::now())
    }

    /// Counts object traces that run their specialised tracer this frame.
    pub fn add_specialised(&self, traces: usize) {
        self.0.lock().unwrap_or_else(|e| e.into_inner())[0].specialised_traces += traces;
    }

    /// Counts object traces with rasterised start points this frame.
    pub fn add_rasterised(&self, traces: usize) {
        self.0.lock().unwrap_or_else(|e| e.into_inner())[0].rasterised_traces += traces;
    }

    /// Counts object traces queued this frame.
    pub fn add_traces(&self, traces: usize) {
        self.0.lock().unwrap_or_else(|e| e.into_inner())[0].traces += traces;
    }

    /// Counts object traces into shadow maps queued this frame.
    pub fn add_shadow_traces(&self, traces: usize) {
        self.0.lock().unwrap_or_else(|e| e.into_inner())[0].shadow_traces += traces;
    }

    /// Counts views' bind groups made this frame.
    pub fn add_bind_groups_made(&self, made: usize) {
        self.0.lock().unwrap_or_else(|e| e.into_inner())[0].bind_groups_made += made;
    }

    /// Records the render pipelines still compiling this frame.
    pub fn set_pipelines_compiling(&self, pipelines: usize) {
        self.0.lock().unwrap_or_else(|e| e.into_inner())[0].pipelines_compiling = pipelines;
    }

    /// Records the GPU buffers the plugin holds this frame.
    pub fn set_gpu_memory(&self, buffers: usize, bytes: u64) {
        let mut t = self.0.lock().unwrap_or_else(|e| e.into_inner());
        (t[0].gpu_buffers, t[0].gpu_bytes) = (buffers, bytes);
    }

    /// Records how many times the program arena's buffers have been made.
    pub fn set_program_arena_builds(&self, builds: u64) {
        self.0.lock().unwrap_or_else(|e| e.into_inner())[0].program_arena_builds = builds;
    }

    /// Records the bytes written into the plugin's buffers this frame.
    pub fn set_uploaded_bytes(&self, bytes: u64) {
        self.0.lock().unwrap_or_else(|e| e.into_inner())[0].uploaded_bytes = bytes;
    }

    /// Closes the last render frame (called first thing each render frame).
    pub fn next_frame(&self) {
        let mut t = self.0.lock().unwrap_or_else(|e| e.into_inner());
        *t = [RenderFrame::default(), t[0]];
    }

    /// The last whole render frame.
    pub fn last(&self) -> RenderFrame {
        self.0.lock().unwrap_or_else(|e| e.into_inner())[1]
    }
}

/// Main world: the render world's last frame into the diagnostics.
pub(crate) fn read_render_cpu_time(time: Res<RenderCpuTime>, mut diagnostics: ResMut<crate::NlstDiagnostics>) {
    let last = time.last();
    diagnostics.render_cpu_ms = last.cpu_ms;
    diagnostics.traces = last.traces;
    diagnostics.specialised_traces = last.specialised_traces;
    diagnostics.rasterised_traces = last.rasterised_traces;
    diagnostics.shadow_traces = last.shadow_traces;
    diagnostics.gpu_buffers = last.gpu_buffers;
    diagnostics.gpu_bytes = last.gpu_bytes;
    diagnostics.uploaded_bytes = last.uploaded_bytes;
    diagnostics.bind_groups_made = last.bind_groups_made;
    diagnostics.pipelines_compiling = last.pipelines_compiling;
    diagnostics.program_arena_builds = last.program_arena_builds;
}

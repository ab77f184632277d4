//! CPU time of the plugin's render-world systems, carried to the main world's
//! [`crate::NlstDiagnostics`] (benchmarks and inspectors read it there).

use std::sync::{Arc, Mutex};
use std::time::Instant;

use bevy::prelude::*;

/// Shared by both worlds: `(this render frame so far, the last whole one)`, ms.
#[derive(Resource, Clone, Default)]
pub(crate) struct RenderCpuTime(Arc<Mutex<(f64, f64)>>);

/// Adds the time until it is dropped to the render frame's total.
pub(crate) struct Timed<'a>(&'a RenderCpuTime, Instant);

impl Drop for Timed<'_> {
    fn drop(&mut self) {
        let ms = self.1.elapsed().as_secs_f64() * 1e3;
        self.0.0.lock().unwrap_or_else(|e| e.into_inner()).0 += ms;
    }
}

impl RenderCpuTime {
    /// Times the caller's scope.
    pub fn scope(&self) -> Timed<'_> {
        Timed(self, Instant::now())
    }

    /// Closes the last render frame's total (called first thing each render frame).
    pub fn next_frame(&self) {
        let mut t = self.0.lock().unwrap_or_else(|e| e.into_inner());
        *t = (0.0, t.0);
    }

    /// The last whole render frame's total.
    pub fn last(&self) -> f64 {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).1
    }
}

/// Main world: the render world's last total into the diagnostics.
pub(crate) fn read_render_cpu_time(time: Res<RenderCpuTime>, mut diagnostics: ResMut<crate::NlstDiagnostics>) {
    diagnostics.render_cpu_ms = time.last();
}

//! Speed against accuracy: every method's knob swept on the same scene, each
//! point judged against the reference (docs/method.md, section 7).
//!
//! - [`sweep`]: one row per (method, knob): error and cost, the columns of
//!   `pareto.csv`.
//! - [`hull_detail`]: adaptive against uniform hull subdivision at equal
//!   accuracy, and GPU memory per object against a dense mesh.
//! - [`stability`]: what breaks, per method, on the scenes where tracers fail.

pub mod hull_detail;
pub mod stability;
mod sweep;

pub use sweep::{BenchConfig, BenchRow, Targets, sweep, targets};

/// Median of some numbers (0 for none).
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// Runs `f` `runs` times (at least once) and returns the last result and the
/// median wall time in milliseconds.
pub(crate) fn timed<T>(runs: usize, mut f: impl FnMut() -> T) -> (T, f64) {
    let mut times = Vec::new();
    let mut out = None;
    for _ in 0..runs.max(1) {
        let start = std::time::Instant::now();
        out = Some(f());
        times.push(start.elapsed().as_secs_f64() * 1e3);
    }
    (out.expect("ran at least once"), median(times))
}

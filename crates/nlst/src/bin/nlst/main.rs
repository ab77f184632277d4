//! `nlst`: render deformed SDF scenes with any tracer, and compare renders.
//!
//! ```text
//! nlst render crates/nlst/scenes/twisted_bar.ron --method nlst --size 256 --out out/nlst
//! nlst render crates/nlst/scenes/twisted_bar.ron --method reference --size 256 --out out/ref
//! nlst compare out/ref out/nlst
//! nlst bench --out out/bench --quick
//! ```

mod bench;
mod chart;
mod images;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use nlst::frame::compare;
use nlst::scene::Scene;
use nlst::trace::Method;

/// Non-linear sphere tracing of deformed signed distance fields.
#[derive(Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene file: writes depth.png (16-bit, see stats.json for the
    /// range), normal.png (16-bit), mask.png (hit white, fold-over red, budget
    /// exhausted blue, Newton failure yellow), shaded.png and stats.json.
    Render {
        /// The scene (.ron): shape, deformations, camera.
        scene: PathBuf,
        /// nlst | reference | sphere (undeformed) | inverse | reduced.
        #[arg(long, default_value = "nlst")]
        method: Method,
        /// Image width and height in pixels.
        #[arg(long, default_value_t = 256)]
        size: u32,
        /// Output directory (created).
        #[arg(long)]
        out: PathBuf,
        /// NLST error tolerance, in pixel footprints of drift per unit distance
        /// (overrides the scene's). Only the Bogacki–Shampine integrator reads
        /// it (a scene's `trace: (integrator: BogackiShampine)`); the default
        /// predictor–corrector has no tolerance.
        #[arg(long)]
        tolerance: Option<f64>,
    },
    /// Sweep every method's knob on the benchmark scenes against the reference:
    /// writes pareto.csv, pareto.png/.svg (error against cost), hull.csv
    /// (adaptive against uniform hulls), stability.md/.json and report.md.
    Bench {
        /// Output directory (created).
        #[arg(long)]
        out: PathBuf,
        /// A smaller sweep at 96x96, about a minute on two cores.
        #[arg(long)]
        quick: bool,
        /// Where the scene files are (default: the crate's scenes/).
        #[arg(long)]
        scenes: Option<PathBuf>,
        /// Sweep only these scenes (comma-separated names).
        #[arg(long)]
        only: Option<String>,
    },
    /// Compare two render directories; prints JSON error metrics of B against A,
    /// depth errors relative to the object size.
    Compare {
        /// The reference render.
        a: PathBuf,
        /// The render judged.
        b: PathBuf,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        Command::Render { scene, method, size, out, tolerance } => {
            if size == 0 || size > 8192 {
                return Err(format!("--size must be in 1..=8192, got {size}"));
            }
            let mut scene = Scene::load(&scene).map_err(|e| e.to_string())?;
            if let Some(t) = tolerance {
                scene.trace.tolerance = t;
            }
            let prepared = scene.prepare().map_err(|e| e.to_string())?;
            // An output directory that cannot be written is reported before the render, not after.
            images::check_writable(&out)?;
            let frame = prepared.render(method, size);
            images::write_frame(&out, &prepared, &frame)?;
            let s = frame.summary();
            println!(
                "{}: {} {}x{} in {:.0} ms: {} hits, {} flagged; {:.2} SDF evals/px, {:.2} Jacobians/px -> {}",
                prepared.scene.name,
                method.name(),
                size,
                size,
                s.cpu_ms,
                s.hits,
                s.fold_overs + s.budget_exhausted + s.failed,
                s.sdf_evals_per_px,
                s.jac_evals_per_px,
                out.display()
            );
            Ok(())
        }
        Command::Bench { out, quick, scenes, only } => {
            bench::run(&out, &scenes.unwrap_or_else(bench::default_scene_dir), quick, only.as_deref())
        }
        Command::Compare { a, b } => {
            let (ia, size) = images::read_frame(&a)?;
            let (ib, _) = images::read_frame(&b)?;
            let metrics = compare(&ia, &ib, size);
            println!("{}", serde_json::to_string_pretty(&metrics).map_err(|e| e.to_string())?);
            Ok(())
        }
    }
}

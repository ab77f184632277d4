//! `nlst bench`: the speed-against-accuracy sweep, the hull-detail table and
//! the stability suite, written as CSV, Markdown and the chart.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use nlst::bench::hull_detail::{HullRow, hull_detail};
use nlst::bench::stability::{StabilityRow, judge_scene, markdown};
use nlst::bench::{BenchConfig, BenchRow, sweep, targets};
use nlst::scene::{PreparedScene, Scene};

use crate::chart;

/// The scenes swept, from the scene directory.
pub const SWEEP_SCENES: [&str; 6] =
    ["twisted_bar", "grabbed_sphere", "lbs_chain", "layered_stack", "pinched_torus", "ffd_box"];

/// Where the scene files are when none is named.
pub fn default_scene_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

fn load(path: &Path) -> Result<PreparedScene, String> {
    Scene::load(path).and_then(Scene::prepare).map_err(|e| e.to_string())
}

fn write(path: &Path, text: &str) -> Result<(), String> {
    fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))
}

pub fn run(out: &Path, scenes: &Path, quick: bool, only: Option<&str>) -> Result<(), String> {
    fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let config = if quick { BenchConfig::quick() } else { BenchConfig::full() };
    let names: Vec<&str> = match only {
        Some(list) => {
            let names: Vec<&str> = list.split(',').collect();
            if let Some(bad) = names.iter().find(|n| !SWEEP_SCENES.contains(n)) {
                return Err(format!("--only: unknown scene `{bad}`; expected some of {}", SWEEP_SCENES.join(", ")));
            }
            names
        }
        None => SWEEP_SCENES.to_vec(),
    };
    let started = std::time::Instant::now();

    let mut rows: Vec<BenchRow> = Vec::new();
    let mut report = String::from("# Targets, per scene\n\n");
    report += "| scene | NLST / undeformed SDF evals (≤ 1.5) | reduced / NLST SDF evals at NLST's p99 (≥ 5) \
| coarsest mesh as accurate as NLST (≥ 256³) | finest mesh: p99 / NLST's, time per geometry change / NLST's (≥ 10) |\n|---|---|---|---|---|\n";
    for &name in &names {
        let scene = load(&scenes.join(format!("{name}.ron")))?;
        eprintln!("sweeping {name} at {0}x{0} ...", config.size);
        let scene_rows = sweep(&scene, &config, |r| {
            eprintln!(
                "  {:<18} {:>6}  p99 {:.2e}  hit/miss {:.3}%  {:.2} SDF/px  {:.1} ms",
                r.method,
                r.knob,
                r.depth_err_p99,
                r.hit_miss_pct,
                r.sdf_evals_per_px,
                r.changed_frame_ms()
            )
        });
        if let Some(t) = targets(&scene_rows) {
            let or_none = |v: Option<String>, none: &str| v.unwrap_or_else(|| none.to_string());
            let _ = writeln!(
                report,
                "| {} | {:.2} | {} | {} | {} |",
                t.scene,
                t.nlst_over_undeformed_evals,
                or_none(t.reduced_over_nlst_evals.map(|v| format!("{v:.1}")), "never as accurate"),
                or_none(t.mesh_resolution_matching_nlst.map(|v| format!("{v}³")), "none swept"),
                or_none(t.finest_mesh.map(|(n, e, time)| format!("{n}³: {e:.1}× the error, {time:.0}× the time")), "-"),
            );
        }
        rows.extend(scene_rows);
        let csv: Vec<String> =
            std::iter::once(BenchRow::HEADER.to_string()).chain(rows.iter().map(BenchRow::csv)).collect();
        write(&out.join("pareto.csv"), &(csv.join("\n") + "\n"))?;
    }
    chart::write(out, &rows)?;

    report += "\n# Hull detail: adaptive against uniform subdivision (coarse hull, cell = size/8)\n\n";
    report += "| scene | adaptive triangles | uniform triangles at equal accuracy | ratio | GPU bytes per object | 256³ mesh bytes |\n|---|---|---|---|---|---|\n";
    let mut hull_rows: Vec<HullRow> = Vec::new();
    for &name in &names {
        let scene = load(&scenes.join(format!("{name}.ron")))?;
        eprintln!("hull detail {name} ...");
        let detail = hull_detail(&scene, scene.object_size() / 8.0, config.size, true);
        if let Some(adaptive) = detail.rows.first() {
            let uniform = detail.rows.last().filter(|_| detail.uniform_over_adaptive_triangles.is_some());
            let _ = writeln!(
                report,
                "| {name} | {} | {} | {} | {} | {} |",
                adaptive.triangles,
                uniform.map_or("none tried".to_string(), |u| format!("{} ({} levels)", u.triangles, u.levels)),
                detail.uniform_over_adaptive_triangles.map_or("-".to_string(), |r| format!("{r:.1}")),
                adaptive.gpu_bytes,
                detail.mesh_256_bytes.map_or("-".to_string(), |b| b.to_string()),
            );
        }
        hull_rows.extend(detail.rows);
    }
    let csv: Vec<String> =
        std::iter::once(HullRow::HEADER.to_string()).chain(hull_rows.iter().map(HullRow::csv)).collect();
    write(&out.join("hull.csv"), &(csv.join("\n") + "\n"))?;

    let mut stability: Vec<StabilityRow> = Vec::new();
    let mut files: Vec<PathBuf> = fs::read_dir(scenes.join("stability"))
        .map_err(|e| format!("{}: {e}", scenes.join("stability").display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "ron"))
        .collect();
    files.sort();
    for file in files {
        let scene = load(&file)?;
        eprintln!("stability {} ...", scene.scene.name);
        stability.extend(judge_scene(&scene, config.size));
    }
    let table = markdown(&stability);
    write(&out.join("stability.md"), &table)?;
    let json = serde_json::to_string_pretty(&stability).map_err(|e| e.to_string())?;
    write(&out.join("stability.json"), &json)?;
    report += "\n# Stability suite\n\n";
    report += &table;
    write(&out.join("report.md"), &report)?;
    println!("{report}");
    println!(
        "wrote {0}/pareto.csv, pareto.png, pareto.svg, hull.csv, stability.md, stability.json, report.md in {1:.0} s",
        out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

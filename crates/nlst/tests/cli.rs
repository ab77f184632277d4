//! The `nlst` tool end to end: render two methods, compare them through the PNG
//! files, and refuse bad arguments with a message.

use std::path::PathBuf;
use std::process::Command;

fn nlst() -> Command {
    Command::new(env!("CARGO_BIN_EXE_nlst"))
}

fn scene(name: &str) -> String {
    format!("{}/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR"))
}

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("nlst-cli-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn render_then_compare_through_the_files() {
    let (a, b) = (out_dir("reference"), out_dir("nlst"));
    for (method, dir) in [("reference", &a), ("nlst", &b)] {
        let out = nlst()
            .args(["render", &scene("grabbed_sphere"), "--method", method, "--size", "64", "--out"])
            .arg(dir)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert!(
            String::from_utf8_lossy(&out.stdout).contains(&dir.display().to_string()),
            "it must say where it wrote"
        );
        for file in ["depth.png", "normal.png", "mask.png", "shaded.png", "stats.json"] {
            assert!(dir.join(file).is_file(), "{method}: {file} missing");
        }
    }
    let out = nlst().arg("compare").arg(&a).arg(&b).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in ["hit_miss_pct", "depth_err_mean", "depth_err_p99", "depth_err_max", "normal_err_median_deg"] {
        assert!(json[key].is_number(), "{key} missing from {json}");
    }
    // The 16-bit files keep the accuracy the tracer has.
    assert!(json["depth_err_p99"].as_f64().unwrap() < 1e-3, "{json}");
    assert!(json["normal_err_median_deg"].as_f64().unwrap() < 1.0, "{json}");
    assert!(json["hit_miss_pct"].as_f64().unwrap() < 1.0, "{json}");
    // A frame compared with itself has no error.
    let out = nlst().arg("compare").arg(&a).arg(&a).output().unwrap();
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["depth_err_max"].as_f64(), Some(0.0));
    let _ = (std::fs::remove_dir_all(&a), std::fs::remove_dir_all(&b));
}

#[test]
fn bad_arguments_and_files_fail_with_a_message() {
    let out =
        nlst().args(["render", &scene("grabbed_sphere"), "--method", "magic", "--out", "/tmp/x"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("nlst, reference"));
    let bad = std::env::temp_dir().join(format!("nlst-cli-bad-{}.ron", std::process::id()));
    std::fs::write(&bad, "Scene(shape: Sphere(radius: -1.0), camera: (eye: (0.0, 0.0, 3.0), target: (0.0, 0.0, 0.0)))")
        .unwrap();
    let out = nlst().arg("render").arg(&bad).args(["--out", "/tmp/x"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("shape.Sphere.radius"), "{err}");
    let _ = std::fs::remove_file(&bad);
    let out = nlst().args(["render", &scene("grabbed_sphere"), "--size", "0", "--out", "/tmp/x"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("--size"));
    let out = nlst().args(["compare", "/nonexistent/a", "/nonexistent/b"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("stats.json"));
}

#[test]
fn bench_writes_the_csv_the_chart_and_the_tables() {
    let dir = out_dir("bench");
    let out = nlst().args(["bench", "--quick", "--only", "twisted_bar", "--out"]).arg(&dir).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let csv = std::fs::read_to_string(dir.join("pareto.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some(
            "scene,method,knob,hit_miss_pct,depth_err_p99,normal_err_median_deg,sdf_evals_per_px,jac_evals_per_px,cpu_ms,mesh_ms,triangles,bytes"
        )
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    for method in
        ["nlst", "nlst_newton", "nlst_pc", "nlst_euler", "nlst_rk4", "reduced", "inverse", "mesh", "undeformed"]
    {
        assert!(rows.iter().any(|r| r[1] == method), "no {method} row");
    }
    for r in &rows {
        assert_eq!(r.len(), 12, "{r:?}");
        assert!(r[3..9].iter().all(|v| v.parse::<f64>().is_ok_and(f64::is_finite)), "{r:?}");
    }
    // A mesh row has its mesh figures; NLST evaluates the SDF, a mesh does not.
    let mesh = rows.iter().find(|r| r[1] == "mesh").unwrap();
    assert!(mesh[9].parse::<f64>().unwrap() > 0.0 && mesh[10].parse::<usize>().unwrap() > 0);
    let nlst_row = rows.iter().find(|r| r[1] == "nlst").unwrap();
    assert!(nlst_row[6].parse::<f64>().unwrap() > 0.5 && mesh[6].parse::<f64>().unwrap() == 0.0);
    // The chart is drawn: a PNG with more than a blank page, and an SVG.
    let png = image::open(dir.join("pareto.png")).unwrap().to_rgb8();
    let coloured = png.pixels().filter(|p| p.0.iter().max().unwrap() - p.0.iter().min().unwrap() > 80).count();
    assert!(coloured > 500, "the chart has {coloured} coloured pixels");
    assert!(std::fs::read_to_string(dir.join("pareto.svg")).unwrap().contains("<svg"));
    assert!(std::fs::read_to_string(dir.join("hull.csv")).unwrap().lines().count() >= 3);
    let stability = std::fs::read_to_string(dir.join("stability.md")).unwrap();
    for scene in ["strong_twist", "large_grab", "elbow_150", "camera_inside", "grazing", "thin_feature"] {
        assert!(stability.contains(scene), "stability table lacks {scene}");
    }
    let bad = nlst().args(["bench", "--quick", "--only", "teapot", "--out"]).arg(&dir).output().unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("unknown scene `teapot`"));
}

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

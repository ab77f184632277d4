//! The stability suite (issue 5): scenes made to break tracers, and what each
//! method does on them. NLST must stay within its error bound on every one;
//! the baselines' failures are pinned where they happen.

use nlst::bench::stability::{StabilityRow, judge_scene, markdown};
use nlst::scene::{PreparedScene, Scene};

const SIZE: u32 = 96;

fn suite(name: &str) -> (PreparedScene, Vec<StabilityRow>) {
    let path = format!("{}/scenes/stability/{name}.ron", env!("CARGO_MANIFEST_DIR"));
    let scene = Scene::load(&path).and_then(Scene::prepare).unwrap_or_else(|e| panic!("{path}: {e}"));
    let rows = judge_scene(&scene, SIZE);
    println!("{}", markdown(&rows));
    (scene, rows)
}

fn method<'a>(rows: &'a [StabilityRow], name: &str) -> &'a StabilityRow {
    rows.iter().find(|r| r.method == name).unwrap_or_else(|| panic!("no row for {name}"))
}

/// Every scene of the suite, with the baselines that break on it.
const SUITE: [(&str, &[&str]); 6] = [
    ("strong_twist", &["inverse", "mesh"]),
    ("large_grab", &["inverse"]),
    ("elbow_150", &["mesh"]),
    ("camera_inside", &[]),
    ("grazing", &["mesh"]),
    ("thin_feature", &["inverse", "mesh"]),
];

#[test]
fn nlst_stays_within_its_bound_where_the_others_fail() {
    for (name, breaking) in SUITE {
        let (_, rows) = suite(name);
        let nlst = method(&rows, "nlst");
        assert!(nlst.within_bound(), "{name}: NLST out of bound: {nlst:?}");
        assert_eq!((nlst.nan_px, nlst.budget_px, nlst.failed_px), (0, 0, 0), "{name}: {nlst:?}");
        for other in ["reduced", "inverse", "mesh"] {
            let row = method(&rows, other);
            assert_eq!(row.nan_px, 0, "{name}: {other} produced NaN");
            let fails = breaking.contains(&other);
            assert_eq!(
                !row.within_bound(),
                fails,
                "{name}: {other} expected to {}: {row:?}",
                if fails { "fail" } else { "pass" }
            );
        }
    }
}

#[test]
fn inverse_mapping_fails_by_overshooting() {
    // Straight-ray tracing of f(D⁻¹(x)) steps past the surface where the
    // deformation compresses space: the failures are overshoot and holes, never short hits.
    for name in ["strong_twist", "thin_feature"] {
        let (_, rows) = suite(name);
        let inverse = method(&rows, "inverse");
        assert!(inverse.overshoot_pct > 1.0, "{name}: {inverse:?}");
        assert!(inverse.short_pct < 0.1, "{name}: {inverse:?}");
    }
    let (_, rows) = suite("thin_feature");
    assert!(method(&rows, "inverse").holes_pct > 1.0, "the thin plate is jumped");
}

#[test]
fn fold_overs_are_flagged_not_judged() {
    // At 150 degrees, skinning folds the inside of the elbow: NLST stops those
    // rays as fold-overs (as the reference does), and the rest stays in bound.
    let (scene, rows) = suite("elbow_150");
    let nlst = method(&rows, "nlst");
    assert!(nlst.fold_px > 0, "no fold-over flagged: {nlst:?}");
    let frame = scene.render(nlst::trace::Method::Nlst, SIZE);
    assert!(frame.summary().max_steps <= scene.scene.trace.max_steps);
    assert!(frame.pixels.iter().all(|p| p.t.is_finite() && p.normal.is_finite()));
}

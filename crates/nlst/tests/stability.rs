//! The stability suite (issue 5): scenes made to break tracers, and what each
//! method does on them. NLST must stay within its error bound on every one;
//! the baselines' failures are pinned where they happen.

use nlst::bench::stability::{StabilityRow, judge, judge_scene, markdown};
use nlst::scene::{PreparedScene, Scene};
use nlst::trace::{Integrator, Method, TraceSettings};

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
const SUITE: [(&str, &[&str]); 11] = [
    ("strong_twist", &["inverse", "mesh"]),
    ("large_grab", &["inverse"]),
    ("elbow_150", &["mesh"]),
    ("camera_inside", &[]),
    ("grazing", &["mesh"]),
    ("thin_feature", &["inverse", "mesh"]),
    ("tight_lattice", &["mesh"]),
    ("tight_lattice_twist", &["mesh"]),
    ("bones_apart", &["mesh"]),
    ("bend_past_half_turn", &["mesh"]),
    ("abrupt_bend", &["mesh"]),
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
    let frame = scene.render(Method::Nlst, SIZE);
    assert!(frame.summary().max_steps <= scene.scene.trace.max_steps);
    assert!(frame.pixels.iter().all(|p| p.t.is_finite() && p.normal.is_finite()));
}

#[test]
fn nlst_steps_across_a_jump_in_j_instead_of_stalling() {
    // A bend whose curvature stops within 1e-6. The predictor–corrector (the
    // default) crosses it: its Newton step, with J from beyond the jump, puts
    // the point back on the ray, within the bound and within budget.
    let (scene, rows) = suite("abrupt_bend");
    let nlst = method(&rows, "nlst");
    assert!(nlst.within_bound() && nlst.budget_px == 0, "{nlst:?}");
    // Bogacki–Shampine's error control rejects every step across it, so
    // forced substeps take them (flagged), and no pixel runs out of budget.
    let bs = TraceSettings { integrator: Integrator::BogackiShampine, ..scene.scene.trace.clone() };
    let reference = scene.render(Method::Reference, SIZE);
    let row = judge(&reference, &scene.render_with(Method::Nlst, SIZE, &bs), scene.object_size());
    assert!(row.forced_px > 0, "no forced substep: {row:?}");
    assert!(row.within_bound() && row.budget_px == 0, "{row:?}");
    // A lattice fitted tightly is C¹ everywhere the hull reaches: no pixel
    // needs a forced substep.
    let (_, rows) = suite("tight_lattice_twist");
    let nlst = method(&rows, "nlst");
    assert_eq!((nlst.forced_px, nlst.budget_px), (0, 0), "{nlst:?}");
}

#[test]
fn the_predictor_corrector_is_as_accurate_as_bogacki_shampine_for_fewer_evaluations() {
    // The default integrator against the adaptive Runge–Kutta one on every
    // scene of the suite: the same bound against the reference, no more hit
    // or miss pixels than it plus a few, and well under its evaluations of
    // D and J (its point: one evaluation per substep instead of three; 0.33
    // to 0.51 of them on these scenes).
    for (name, _) in SUITE {
        let (scene, rows) = suite(name);
        let pc = method(&rows, "nlst");
        let bs = TraceSettings { integrator: Integrator::BogackiShampine, ..scene.scene.trace.clone() };
        let reference = scene.render(Method::Reference, SIZE);
        let (pc_frame, bs_frame) = (scene.render(Method::Nlst, SIZE), scene.render_with(Method::Nlst, SIZE, &bs));
        let bs = judge(&reference, &bs_frame, scene.object_size());
        let wrong = |r: &StabilityRow| r.holes_pct + r.ghost_pct;
        let (pc_evals, bs_evals) = (pc_frame.summary().jac_evals_per_px, bs_frame.summary().jac_evals_per_px);
        println!(
            "{name}: D and J per pixel {pc_evals:.2} (Bogacki–Shampine {bs_evals:.2}); wrong {:.3}% ({:.3}%)",
            wrong(pc),
            wrong(&bs)
        );
        assert!(pc.within_bound(), "{name}: {pc:?}");
        assert!(wrong(pc) <= wrong(&bs) + 0.05, "{name}: {pc:?} against {bs:?}");
        // The camera inside the hull spends its evaluations on the start
        // point's continuation, which both share.
        if name != "camera_inside" {
            assert!(pc_evals <= 0.6 * bs_evals, "{name}: {pc_evals} against {bs_evals}");
        }
    }
}

#[test]
fn reference_finds_a_sliver_thinner_than_its_step() {
    // A plate 0.6 mm thick, seen 35° off its normal: each ray's path through
    // it (0.73 mm) is a third of the reference's 2.3 mm step, so a march of
    // fixed steps would miss about two rays in three. The Lipschitz check
    // re-marches every step that could hide the plate.
    let text = r#"Scene(
        name: "sliver",
        shape: Box(half_extents: (0.8, 0.8, 0.0003)),
        deformations: [Twist((origin: (0.0, 0.0, 0.0), axis: (0.0, 1.0, 0.0), rate: 0.2))],
        camera: (eye: (1.7, 0.4, 2.4), target: (0.0, 0.0, 0.0), fov_y_degrees: 40.0),
    )"#;
    let scene = Scene::from_ron(text, "sliver").and_then(Scene::prepare).unwrap();
    let step = scene.scene.trace.reference_step * scene.sdf.size();
    assert!(0.0006 / 35f64.to_radians().cos() < step / 3.0, "the plate is not thinner than a step: {step}");
    let reference = scene.render(Method::Reference, 48);
    let nlst = scene.render(Method::Nlst, 48);
    let row = nlst::bench::stability::judge(&reference, &nlst, scene.object_size());
    let hits = reference.summary().hits;
    println!("the reference hits the plate on {hits} pixels");
    assert!(hits > 1000, "the plate covers too little of the image: {hits} px");
    assert!(row.holes_pct == 0.0 && row.depth_err_p99 < 1e-3, "{row:?}");
    // Where NLST hits the plate's faces the reference does too; NLST's only
    // extra hits are rays passing the rim within its hit threshold.
    for (r, n) in reference.pixels.iter().zip(&nlst.pixels) {
        let on_face = n.rest.x.abs() < 0.8 && n.rest.y.abs() < 0.8;
        if n.outcome == nlst::trace::Outcome::Hit && on_face {
            assert_eq!(
                r.outcome,
                nlst::trace::Outcome::Hit,
                "the reference missed the plate where NLST hit it at {}",
                n.rest
            );
        }
    }
}

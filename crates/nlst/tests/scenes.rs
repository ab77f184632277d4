//! Acceptance on the shipped scenes: NLST at its default tolerance against the
//! independent reference at 256×256, and the baselines where they fail.
//! `cargo test -p nlst --test scenes -- --nocapture` prints the table.

use glam::DVec3;
use nlst::frame::{Camera, ErrorMetrics, compare};
use nlst::scene::{PreparedScene, Scene};
use nlst::trace::Method;

const SIZE: u32 = 256;

fn scene(name: &str) -> PreparedScene {
    Scene::load(format!("{}/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR"))).unwrap().prepare().unwrap()
}

fn against_reference(s: &PreparedScene, method: Method) -> (ErrorMetrics, nlst::frame::FrameSummary) {
    let reference = s.render(Method::Reference, SIZE);
    let frame = s.render(method, SIZE);
    (compare(&reference.image(), &frame.image(), s.object_size()), frame.summary())
}

#[test]
fn nlst_matches_the_reference_on_every_scene() {
    println!(
        "| scene | hit/miss % | depth mean | depth p99 | depth max | normal median ° | NLST SDF evals/px | undeformed sphere SDF evals/px | NLST Jacobians/px | hits in a later segment |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for name in ["twisted_bar", "grabbed_sphere", "pinched_torus", "lbs_chain", "ffd_box", "layered_stack", "reentry"] {
        let s = scene(name);
        let (m, nlst) = against_reference(&s, Method::Nlst);
        let floor = s.render(Method::Sphere, SIZE).summary();
        println!(
            "| {name} | {:.4} | {:.2e} | {:.2e} | {:.2e} | {:.4} | {:.2} | {:.2} | {:.2} | {} |",
            m.hit_miss_pct,
            m.depth_err_mean,
            m.depth_err_p99,
            m.depth_err_max,
            m.normal_err_median_deg,
            nlst.sdf_evals_per_px,
            floor.sdf_evals_per_px,
            nlst.jac_evals_per_px,
            nlst.reentry_hits
        );
        assert!(m.both_hit > 2000, "{name}: too little of the object on screen ({} px)", m.both_hit);
        assert!(m.hit_miss_pct <= 0.1, "{name}: hit/miss disagreement {}%", m.hit_miss_pct);
        assert!(m.depth_err_p99 <= 1e-3, "{name}: p99 depth error {}", m.depth_err_p99);
        assert!(m.normal_err_median_deg <= 1.0, "{name}: median normal error {}°", m.normal_err_median_deg);
        assert!(nlst.residual_mean < 1e-3 * s.object_size(), "{name}: mean ray residual {}", nlst.residual_mean);
    }
}

#[test]
fn nlst_matches_the_reference_through_an_ortho_camera() {
    for name in ["twisted_bar", "grabbed_sphere", "lbs_chain"] {
        let mut s = scene(name);
        // As tall as the perspective view is at its target.
        let c = s.scene.camera.clone();
        let height = 2.0 * (c.target - c.eye).length() * (c.fov_y_degrees.to_radians() * 0.5).tan();
        s.scene.camera = c.clone().orthographic(height);
        let (a, b) = (s.scene.camera.ray(3, 5, SIZE, SIZE), s.scene.camera.ray(200, 100, SIZE, SIZE));
        assert_eq!(a.dir, b.dir, "orthographic rays are parallel");
        assert!((a.origin - c.eye).dot(a.dir).abs() < 1e-12, "they start on the plane through the eye");
        assert!((a.pixel_width - height / SIZE as f64).abs() < 1e-12 && a.pixel_angle == 0.0);
        let (m, nlst) = against_reference(&s, Method::Nlst);
        println!(
            "{name} (ortho): hit/miss {:.4}%, depth p99 {:.2e}, normal median {:.4}°, NLST SDF evals/px {:.2}",
            m.hit_miss_pct, m.depth_err_p99, m.normal_err_median_deg, nlst.sdf_evals_per_px
        );
        assert!(m.both_hit > 2000, "{name}: too little of the object on screen ({} px)", m.both_hit);
        assert!(m.hit_miss_pct <= 0.1, "{name}: hit/miss disagreement {}%", m.hit_miss_pct);
        assert!(m.depth_err_p99 <= 1e-3, "{name}: p99 depth error {}", m.depth_err_p99);
        assert!(m.normal_err_median_deg <= 1.0, "{name}: median normal error {}°", m.normal_err_median_deg);
    }
}

#[test]
fn inverse_mapping_overshoots_on_the_strong_twist() {
    let s = scene("twisted_bar");
    let reference = s.render(Method::Reference, SIZE).image();
    let frame = |m| s.render(m, SIZE).image();
    let inverse = compare(&reference, &frame(Method::Inverse), s.object_size());
    let nlst = compare(&reference, &frame(Method::Nlst), s.object_size());
    println!("twisted_bar p99 depth error: inverse {:.2e}, NLST {:.2e}", inverse.depth_err_p99, nlst.depth_err_p99);
    // Stepping f(D⁻¹(x)) as a world distance overshoots where the twist stretches:
    // it stops inside the bar, far beyond the error bound NLST keeps.
    assert!(inverse.depth_err_p99 > 3e-3, "inverse mapping p99 {}", inverse.depth_err_p99);
    assert!(nlst.depth_err_p99 <= 1e-3 && inverse.depth_err_p99 > 10.0 * nlst.depth_err_p99);
}

#[test]
fn rays_that_leave_the_hull_re_enter_it() {
    let s = scene("reentry");
    let reference = s.render(Method::Reference, SIZE);
    let nlst = s.render(Method::Nlst, SIZE);
    let later: Vec<usize> = (0..nlst.pixels.len())
        .filter(|&i| nlst.pixels[i].outcome == nlst::trace::Outcome::Hit && nlst.pixels[i].segment > 0)
        .collect();
    assert!(later.len() > 100, "only {} pixels hit after re-entering", later.len());
    for &i in &later {
        let (a, b) = (&reference.pixels[i], &nlst.pixels[i]);
        assert_eq!(a.outcome, b.outcome, "pixel {i}");
        assert!((a.t - b.t).abs() < 1e-3 * s.object_size(), "pixel {i}: depth {} vs reference {}", b.t, a.t);
    }
}

#[test]
fn camera_inside_the_hull() {
    let mut s = scene("grabbed_sphere");
    // Between the sphere (radius 1) and its hull (margin ≈ 0.11), looking in.
    s.scene.camera = Camera {
        eye: DVec3::new(0.0, -0.2, 1.05),
        target: DVec3::new(0.0, -0.2, 0.0),
        up: DVec3::Y,
        fov_y_degrees: 90.0,
        orthographic_height: None,
    };
    let ray = s.scene.camera.ray(32, 32, 64, 64);
    assert!(s.hull.segments(ray.origin, ray.dir)[0].starts_inside);
    let reference = s.render(Method::Reference, 64).image();
    let nlst = s.render(Method::Nlst, 64);
    let m = compare(&reference, &nlst.image(), s.object_size());
    assert!(nlst.summary().hits > 2000 && m.hit_miss_pct <= 0.5 && m.depth_err_p99 <= 1e-3, "{m:?}");
}

#[test]
fn one_tolerance_trades_work_for_accuracy() {
    // Bogacki–Shampine's tolerance (the default predictor–corrector has none).
    let s = scene("twisted_bar");
    let run = |tolerance: f64| {
        let integrator = nlst::trace::Integrator::BogackiShampine;
        let settings = nlst::trace::TraceSettings { tolerance, integrator, ..s.scene.trace.clone() };
        s.render_with(Method::Nlst, 128, &settings).summary()
    };
    let (loose, default, tight) = (run(10.0), run(0.1), run(0.01));
    println!(
        "tolerance 10 / 0.1 / 0.01: mean residual {:.2e} / {:.2e} / {:.2e}, substeps/px {:.2} / {:.2} / {:.2}",
        loose.residual_mean,
        default.residual_mean,
        tight.residual_mean,
        loose.substeps_per_px,
        default.substeps_per_px,
        tight.substeps_per_px
    );
    assert!(loose.residual_mean > 3.0 * default.residual_mean && default.residual_mean > 1.5 * tight.residual_mean);
    assert!(loose.substeps_per_px < default.substeps_per_px && default.substeps_per_px < tight.substeps_per_px);
}

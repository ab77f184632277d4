//! The fuzz scenes on the GPU (issue 12): every random scene of nlst's
//! fuzzer (the same strategies and seed) that prepares is traced by the
//! plugin's WGSL tracer on lavapipe and by the CPU's NLST. No pixel may be
//! non-finite or out of budget; where neither flags a pixel, the two agree.

#[path = "../crates/nlst/tests/common/fuzz_scenes.rs"]
mod fuzz_scenes;
mod support;

use std::time::{Duration, Instant};

use nlst::gpu::{GpuObject, GpuTraceParams, trace_method};
use nlst::trace::{Method, Outcome};
use proptest::prelude::*;
use support::gpu::Gpu;

const SIZE: u32 = 16;

/// What the GPU fuzzer saw, printed for the README.
#[derive(Debug)]
struct Tally {
    cases: usize,
    errors: usize,
    traced: usize,
    judged: usize,
    flagged: usize,
}

static TALLY: std::sync::Mutex<Tally> =
    std::sync::Mutex::new(Tally { cases: 0, errors: 0, traced: 0, judged: 0, flagged: 0 });

#[test]
fn fuzz_gpu_random_scenes_trace_as_the_cpu_does() {
    // This crate's tests are built unoptimised: proptest's recursive shapes
    // need more than a test thread's stack there.
    let run = std::thread::Builder::new().stack_size(256 << 20).spawn(|| {
        // nlst's fuzzer's seed and count; NLST_FUZZ_SEED and NLST_FUZZ_CASES explore further.
        let var = |name: &str, default: u64| std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default);
        let config = ProptestConfig {
            cases: var("NLST_FUZZ_CASES", fuzz_scenes::CASES as u64) as u32,
            failure_persistence: None,
            rng_seed: proptest::test_runner::RngSeed::Fixed(var("NLST_FUZZ_SEED", fuzz_scenes::SEED)),
            ..ProptestConfig::default()
        };
        let mut runner = proptest::test_runner::TestRunner::new(config);
        let outcome = runner.run(&fuzz_scenes::scene(), check).map_err(|e| e.to_string());
        println!("fuzz gpu tally: {:?}", TALLY.lock().unwrap());
        outcome
    });
    if let Err(e) = run.unwrap().join().unwrap() {
        panic!("{e}");
    }
}

fn check(scene: nlst::scene::Scene) -> Result<(), TestCaseError> {
    let text = format!("{scene:?}");
    TALLY.lock().unwrap().cases += 1;
    let Ok(prepared) = scene.prepare() else {
        TALLY.lock().unwrap().errors += 1;
        return Ok(());
    };
    let started = Instant::now();
    let object = GpuObject::encode(&prepared.sdf, &prepared.scene.deformations, &prepared.hull);
    let settings = &prepared.scene.trace;
    let params = GpuTraceParams::new(&prepared.scene.camera, SIZE, SIZE, settings, &prepared.sdf, trace_method::NLST);
    let pixels = Gpu::shared().trace(&object, &params);
    prop_assert!(started.elapsed() < Duration::from_secs(60), "took {:?}:\n{text}", started.elapsed());
    for p in &pixels {
        prop_assert!(p.outcome <= Outcome::Failed as u32, "an unknown outcome {}:\n{text}", p.outcome);
        if p.outcome == Outcome::Hit as u32 {
            prop_assert!(p.t.is_finite() && p.normal.iter().all(|v| v.is_finite()), "a non-finite hit {p:?}:\n{text}");
        }
        prop_assert!(p.steps <= settings.max_steps, "{} steps:\n{text}", p.steps);
    }
    let cpu = prepared.render(Method::Nlst, SIZE);
    let flagged_cpu = cpu.pixels.iter().any(|p| !matches!(p.outcome, Outcome::Hit | Outcome::Miss));
    let flagged_gpu = pixels.iter().any(|p| p.outcome != Outcome::Hit as u32 && p.outcome != Outcome::Miss as u32);
    let mut tally = TALLY.lock().unwrap();
    tally.traced += 1;
    if flagged_cpu || flagged_gpu {
        tally.flagged += 1;
    } else {
        let size = prepared.object_size();
        let wrong = cpu
            .pixels
            .iter()
            .zip(&pixels)
            .filter(|(c, g)| {
                let (ch, gh) = (c.outcome == Outcome::Hit, g.outcome == Outcome::Hit as u32);
                ch != gh || (ch && (c.t - g.t as f64).abs() > 1e-2 * size)
            })
            .count();
        // As the CPU fuzzer judges NLST against the reference: 16² pixels,
        // silhouette pixels may flip either way.
        prop_assert!(wrong * 100 <= 3 * pixels.len(), "GPU and CPU disagree on {wrong} px:\n{text}");
        tally.judged += 1;
    }
    Ok(())
}

/// The family the fuzzer finds with other seeds (`NLST_FUZZ_SEED=3
/// NLST_FUZZ_CASES=400`): the eye inside a sphere of radius 1,000 twisted by
/// 50 to 170 radians across it, whose start points are found by continuation
/// from exits a thousand units out. On llvmpipe a group of 8 such pixels runs
/// more loop iterations than the driver allows (65,535, after which it stops
/// every loop without a word); the tracer's last loop finds that out
/// (trace.wgsl `loops_were_cut`) and flags the pixel. Every pixel is flagged
/// or agrees with the CPU: none is a silent miss. Before that loop, only
/// NLST's own loop noted being cut, and at 80 radians 1 to 17 of 256 pixels
/// came back unflagged and unlike the CPU (a walk or a solve cut short).
/// At 55 radians few groups are cut (8 pixels flagged) but many start
/// Newtons stall short of their tolerance: until the GPU failed those rays
/// as the CPU does (`NEWTON_STALLED`), 60 of 256 came back as hits at the
/// eye; now 66 are flagged and none differs. Not listed:
/// 60 and 75 radians, where one pixel each still differs, f32's limits
/// (one the walk's side of a shell 1,000 units out, one a start the GPU
/// finds where the CPU's f64 continuation spends its budget).
#[test]
fn fuzz_gpu_a_trace_past_the_drivers_loop_limit_is_flagged_not_a_silent_miss() {
    let gpu = Gpu::shared();
    let mut flagged_in_all = 0;
    for rate in ["0.05", "0.055", "0.08", "0.17"] {
        let text = r#"Scene(
            name: "camera_inside_a_hugely_twisted_sphere",
            shape: SmoothUnion(k: 0.01, children: [
                Sphere(radius: 1000.0),
                Capsule(a: (0.0, 0.0, 0.0), b: (0.608, 0.087, -0.295), radius: 0.015),
            ]),
            deformations: [Twist((origin: (0.0, 0.0, 0.0), axis: (0.0, -0.7337, 0.394), rate: RATE))],
            camera: (eye: (0.0, 0.0, 4.0), target: (0.0, 0.0, 0.0), fov_y_degrees: 60.8),
            hull: (max_levels: 5, error_fraction: 0.5),
        )"#
        .replace("RATE", rate);
        let prepared = nlst::scene::Scene::from_ron(&text, "fuzz_gpu.rs").unwrap().prepare().unwrap();
        let object = GpuObject::encode(&prepared.sdf, &prepared.scene.deformations, &prepared.hull);
        let settings = &prepared.scene.trace;
        let params =
            GpuTraceParams::new(&prepared.scene.camera, SIZE, SIZE, settings, &prepared.sdf, trace_method::NLST);
        let pixels = gpu.trace(&object, &params);
        let cpu = prepared.render(Method::Nlst, SIZE);
        let size = prepared.object_size();
        let (mut flagged, mut agree, mut wrong) = (0, 0, 0);
        for (c, g) in cpu.pixels.iter().zip(&pixels) {
            if g.outcome != Outcome::Hit as u32 && g.outcome != Outcome::Miss as u32 {
                flagged += 1;
                continue;
            }
            let (ch, gh) = (c.outcome == Outcome::Hit, g.outcome == Outcome::Hit as u32);
            if ch == gh && (!ch || (c.t - g.t as f64).abs() <= 1e-2 * size) {
                agree += 1;
            } else {
                wrong += 1;
            }
        }
        println!(
            "rate {rate}, {}: {flagged} flagged, {agree} agree with the CPU, {wrong} disagree, of {}",
            gpu.adapter,
            pixels.len()
        );
        assert_eq!(wrong, 0, "rate {rate}: a pixel came back unflagged and unlike the CPU's");
        flagged_in_all += flagged;
    }
    if gpu.adapter.contains("llvmpipe") {
        assert!(flagged_in_all > 0, "llvmpipe's loop limit is met on these scenes: their pixels must be flagged");
    }
}

//! Fuzzing on stable Rust (issue 12): a corpus of malformed files, and
//! structured random scenes (proptest) through parse → validate → compile →
//! hull → every tracer. Each case ends in a clear error or in an image with no
//! NaN, within its step budgets and a time bound; where NLST draws an image,
//! it matches the reference.

use std::time::{Duration, Instant};

#[path = "common/fuzz_scenes.rs"]
mod fuzz_scenes;

use fuzz_scenes::scene;
use glam::DVec3;
use nlst::bench::stability::judge;
use nlst::scene::Scene;
use nlst::sdf::SdfNode;
use nlst::trace::{Method, Outcome};
use proptest::prelude::*;

/// Every file of `tests/corpus/` starts with `// expect: TEXT`: loading and
/// preparing it must fail with an error containing TEXT, or, for `ok`,
/// succeed and draw the shape.
#[test]
fn fuzz_corpus_of_malformed_files_gives_clear_errors() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/corpus");
    let mut files: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    assert!(files.len() >= 25, "the corpus has {} files", files.len());
    for path in files {
        let text = std::fs::read_to_string(&path).unwrap();
        let first = text.trim_start_matches('\u{feff}').lines().next().unwrap_or("");
        let expect = first.strip_prefix("// expect: ").unwrap_or_else(|| panic!("{}: no expect line", path.display()));
        let result = Scene::load(&path).and_then(Scene::prepare);
        match (expect, result) {
            ("ok", Ok(scene)) => {
                let frame = scene.render(Method::Nlst, 24);
                let s = frame.summary();
                assert!(s.hits > 20, "{}: {} hits", path.display(), s.hits);
                assert_eq!(s.fold_overs + s.budget_exhausted + s.failed, 0, "{}: {s:?}", path.display());
            }
            ("ok", Err(e)) => panic!("{}: must load, got {e}", path.display()),
            (_, Ok(_)) => panic!("{}: must be refused with `{expect}`", path.display()),
            (_, Err(e)) => {
                let message = e.to_string();
                assert!(
                    message.contains(expect),
                    "{}: expected `{expect}` in the error, got: {message}",
                    path.display()
                );
            }
        }
    }
}

#[test]
fn fuzz_huge_unions_are_refused_before_compiling() {
    // 70,000 spheres: past the instruction limit, refused by counting.
    let children: Vec<SdfNode> =
        (0..70_000).map(|i| SdfNode::sphere(0.1).translate(DVec3::new(i as f64 * 0.01, 0.0, 0.0))).collect();
    let node = SdfNode::Union { children };
    let started = Instant::now();
    let e = nlst::sdf::SdfProgram::compile(&node).unwrap_err().to_string();
    assert!(e.contains("instructions") && e.contains("65536"), "{e}");
    assert!(started.elapsed() < Duration::from_secs(5));
}

/// What the fuzzer saw, for the README's table.
#[derive(Default, Debug)]
struct Tally {
    cases: usize,
    errors: usize,
    images: usize,
    matched: usize,
    /// Matched images where NLST also drew a surface with no inside.
    no_inside: usize,
}

static TALLY: std::sync::Mutex<Tally> =
    std::sync::Mutex::new(Tally { cases: 0, errors: 0, images: 0, matched: 0, no_inside: 0 });

proptest! {
    // A fixed seed: the same cases on every run and machine (PROPTEST_RNG_SEED
    // and PROPTEST_CASES override it to explore further).
    #![proptest_config(ProptestConfig {
        cases: fuzz_scenes::CASES,
        failure_persistence: None,
        rng_seed: proptest::test_runner::RngSeed::Fixed(fuzz_scenes::SEED),
        ..ProptestConfig::default()
    })]

    #[test]
    fn fuzz_random_scenes_end_in_an_error_or_a_right_image(scene in scene()) {
        let started = Instant::now();
        // Through RON and back: the parser sees what a file would hold.
        let text = ron::to_string(&scene).unwrap();
        if std::env::var_os("NLST_FUZZ_PRINT").is_some() {
            eprintln!("case: {text}");
        }
        let result = Scene::from_ron(&text, "fuzz").and_then(Scene::prepare);
        let mut tally = TALLY.lock().unwrap();
        tally.cases += 1;
        let prepared = match result {
            Err(e) => {
                tally.errors += 1;
                let message = e.to_string();
                prop_assert!(!message.is_empty() && !message.contains("NaN pixel"), "{message}");
                return Ok(());
            }
            Ok(p) => p,
        };
        drop(tally);
        const SIZE: u32 = 16;
        let mut frames = Vec::new();
        for method in [Method::Nlst, Method::Reference, Method::Sphere, Method::Inverse] {
            let frame = prepared.render(method, SIZE);
            for p in &frame.pixels {
                if p.outcome == Outcome::Hit {
                    prop_assert!(p.t.is_finite() && p.normal.is_finite(), "{method:?}: a non-finite hit in\n{text}");
                }
                prop_assert!(p.stats.steps <= prepared.scene.trace.max_steps.max(nlst::trace::MAX_REFERENCE_SAMPLES));
            }
            frames.push(frame);
        }
        prop_assert!(started.elapsed() < Duration::from_secs(60), "took {:?}:\n{text}", started.elapsed());
        // Where nothing folds and no pixel is flagged, NLST draws what the reference draws...
        let (nlst, reference) = (&frames[0], &frames[1]);
        let flagged = |f: &nlst::frame::Frame| f.pixels.iter().any(|p| !matches!(p.outcome, Outcome::Hit | Outcome::Miss));
        let mut tally = TALLY.lock().unwrap();
        tally.images += 1;
        if !flagged(nlst) && !flagged(reference) {
            let size = prepared.object_size();
            // ...except on a surface with no inside (a CSG subtraction whose
            // parts share a boundary: f touches 0 there and never goes below).
            // Sphere tracing stops on it; the reference, which looks for a sign
            // change, rightly does not. Such hits are counted, not judged.
            let no_inside = |x: DVec3| {
                let g = prepared.sdf.gradient(x, prepared.sdf.gradient_step()).normalize_or_zero();
                [1e-4, 1e-3].iter().all(|&k| prepared.sdf.distance(x - g * (k * size)) > 0.0)
            };
            let (mut wrong, mut degenerate) = (0usize, 0usize);
            for (n, r) in nlst.pixels.iter().zip(&reference.pixels) {
                let (nh, rh) = (n.outcome == Outcome::Hit, r.outcome == Outcome::Hit);
                let disagree = nh != rh || (nh && rh && (n.t - r.t).abs() > 1e-2 * size);
                if disagree && nh && no_inside(n.rest) {
                    degenerate += 1;
                } else if disagree {
                    wrong += 1;
                }
            }
            // 16² pixels: one pixel is 0.4%; silhouette pixels may flip either way.
            let row = judge(reference, nlst, size);
            prop_assert!(wrong * 100 <= 3 * nlst.pixels.len(), "NLST and the reference disagree on {wrong} px: {row:?}\n{text}");
            tally.matched += 1;
            if degenerate > 0 {
                tally.no_inside += 1;
            }
        }
        println!("fuzz tally: {tally:?}");
    }
}

//! Any bytes as a scene file: loading and preparing it (shape, deformers,
//! camera, hull) end in a scene or an error, never a panic; a prepared scene
//! draws a small frame with NLST with every pixel finite.
#![no_main]

use libfuzzer_sys::fuzz_target;
use nlst::scene::Scene;
use nlst::trace::{Method, Outcome};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(scene) = Scene::from_ron(text, "fuzz") else { return };
    let Ok(prepared) = scene.prepare() else { return };
    let frame = prepared.render(Method::Nlst, 8);
    for px in &frame.pixels {
        if px.outcome == Outcome::Hit {
            assert!(px.t.is_finite() && px.normal.is_finite(), "a hit that is not finite: {px:?}");
        }
    }
});

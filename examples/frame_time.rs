//! Frame time of the showcase scene at 512×512 (headless; on lavapipe these are
//! CPU times of software rendering): NLST, the same objects undeformed (the
//! cost floor), and the meshes alone, measured in one run.
//!
//! ```sh
//! cargo run --example frame_time
//! ```

#[path = "showcase/scene.rs"]
mod scene;

use std::time::{Duration, Instant};

use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;
use bevy_nlst::prelude::*;

const SIZE: u32 = 512;
const FRAMES: usize = 5;

#[derive(Clone, Copy, Debug)]
enum Variant {
    Nlst,
    Undeformed,
    MeshesOnly,
}

/// Median frame time, median CPU time of the hull updates, hull triangles.
fn median_ms(variant: Variant) -> (f64, f64, usize) {
    let mut app = App::new();
    app.add_plugins(bevy_nlst::headless::headless_default_plugins().disable::<bevy::log::LogPlugin>())
        .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_millis(100)))
        .add_plugins(NlstPlugin)
        .insert_resource(NlstSettings {
            method: if matches!(variant, Variant::Undeformed) { NlstMethod::Undeformed } else { NlstMethod::Nlst },
            ..default()
        })
        .add_systems(Startup, scene::setup)
        .add_systems(Update, (scene::animate, scene::orbit));
    scene::headless_camera(&mut app, SIZE);
    scene::wait_for_hulls(&mut app);
    if matches!(variant, Variant::MeshesOnly) {
        let shapes: Vec<Entity> =
            app.world_mut().query_filtered::<Entity, With<SdfShape>>().iter(app.world()).collect();
        for e in shapes {
            app.world_mut().entity_mut(e).insert(Visibility::Hidden);
        }
    }
    app.update();
    let triangles = app.world_mut().query::<&ComputedSdfHull>().iter(app.world()).map(|h| h.triangle_count()).sum();
    let mut times: Vec<(f64, f64)> = (0..FRAMES)
        .map(|_| {
            let start = Instant::now();
            app.update();
            (start.elapsed().as_secs_f64() * 1e3, app.world().resource::<NlstDiagnostics>().hull_update_ms)
        })
        .collect();
    times.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut hull: Vec<f64> = times.iter().map(|t| t.1).collect();
    hull.sort_by(f64::total_cmp);
    (times[FRAMES / 2].0, hull[FRAMES / 2], triangles)
}

fn main() {
    println!("showcase at {SIZE}x{SIZE}, median of {FRAMES} frames (whole frame: animation, hull updates, rendering)");
    for variant in [Variant::Nlst, Variant::Undeformed, Variant::MeshesOnly] {
        let (ms, hull_ms, triangles) = median_ms(variant);
        println!(
            "{:<11} {ms:>9.1} ms/frame, of which {hull_ms:.1} ms CPU hull updates ({triangles} hull triangles)",
            format!("{variant:?}")
        );
    }
}

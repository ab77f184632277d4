//! Per-frame CPU cost of skinning an SDF object, for generated skeletons of 16
//! and 64 joints (a snake: one capsule per bone), with automatic bone weights
//! and with the same weights baked into a volume. Each frame every joint turns,
//! so each frame poses the skin (`skin_update_ms`) and encodes the new stack
//! for the GPU, which re-deforms the hull (`hull_update_ms`; the hull's
//! triangles were chosen once, at the first pose).
//! Joints per sample: how many joints one evaluation of `D` and `J` blends,
//! over the hull's vertices, and how many bone distances it computes.
//!
//! ```sh
//! cargo run --release --example skin_bench
//! ```

#[path = "support/snake.rs"]
#[allow(dead_code)] // the mesh half serves frame_budget
mod snake;

use std::time::Duration;

use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;
use bevy_nlst::prelude::*;
use nlst::bench::median;
use nlst::glam::DVec3;
use snake::BONE;

const FRAMES: usize = 20;

fn main() {
    println!("SDF skin update per frame, median of {FRAMES} frames, every joint moving (CPU)");
    println!(
        "joints | weights | skin_update_ms | hull_update_ms | hull triangles | joints blended / sample | bone distances / sample"
    );
    for joints in [16, 64] {
        for volume in [false, true] {
            let mut app = App::new();
            app.add_plugins(bevy_nlst::headless::headless_default_plugins().disable::<bevy::log::LogPlugin>())
                .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_millis(16)))
                .add_plugins(NlstPlugin);
            app.finish();
            app.cleanup();
            let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(snake::body(joints)).expect("valid"));
            snake::spawn_sdf_snake(app.world_mut(), sdf, joints, volume, Transform::IDENTITY);
            app.update();
            let chain: Vec<(Entity, usize)> = app
                .world_mut()
                .query::<(Entity, &snake::SnakeJoint)>()
                .iter(app.world())
                .map(|(e, j)| (e, j.0))
                .collect();
            let (mut skin_ms, mut hull_ms) = (Vec::new(), Vec::new());
            for frame in 0..FRAMES {
                for &(e, j) in &chain {
                    let angle = snake::bend(j, frame as f32 * 0.1);
                    app.world_mut().get_mut::<Transform>(e).expect("joint").rotation = Quat::from_rotation_z(angle);
                }
                app.update();
                let d = app.world().resource::<NlstDiagnostics>();
                skin_ms.push(d.skin_update_ms);
                hull_ms.push(d.hull_update_ms);
            }
            let mut query = app.world_mut().query::<(&SdfDeformer, &SdfSkin)>();
            let (layer, _) = query.single(app.world()).expect("one skin");
            let Deformer::Skin(skin) = &layer.deformer else { panic!("the skin layer is posed") };
            // Joints per sample over points along the body (the hull's region).
            let samples: Vec<DVec3> = (0..2000)
                .map(|i| {
                    let t = i as f64 / 2000.0;
                    DVec3::new(
                        t * joints as f64 * BONE as f64,
                        0.15 * (i as f64 * 0.7).sin(),
                        0.15 * (i as f64 * 1.3).cos(),
                    )
                })
                .collect();
            let blended = samples.iter().map(|x| skin.weights(*x).len() as f64).sum::<f64>() / samples.len() as f64;
            let distances = if volume { 0 } else { joints };
            let triangles: usize =
                app.world_mut().query::<&ComputedSdfHull>().iter(app.world()).map(|h| h.triangle_count()).sum();
            println!(
                "{joints:>6} | {:<7} | {:>14.3} | {:>14.2} | {:>14} | {blended:>23.2} | {distances:>23}",
                if volume { "volume" } else { "bones" },
                median(skin_ms),
                median(hull_ms),
                triangles
            );
        }
    }
}

//! Per-frame CPU cost of skinning an SDF object, for generated skeletons of 16
//! and 64 joints (a snake: one capsule per bone), with automatic bone weights
//! and with the same weights baked into a volume. Each frame every joint turns,
//! so each frame poses the skin (`skin_update_ms`) and rebuilds the hull from
//! the new stack (`hull_update_ms`: deform, subdivide, BVH, GPU encoding).
//! Joints per sample: how many joints one evaluation of `D` and `J` blends,
//! over the hull's vertices, and how many bone distances it computes.
//!
//! ```sh
//! cargo run --release --example skin_bench
//! ```

use std::sync::Arc;
use std::time::Duration;

use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;
use bevy_nlst::prelude::*;
use nlst::bench::median;
use nlst::deform::WeightVolume;
use nlst::glam::DVec3;

const FRAMES: usize = 20;
const BONE: f32 = 0.25;
const RADIUS: f64 = 0.1;

/// The snake's joints, spawned as a chain of entities, and its SDF.
fn spawn_snake(app: &mut App, joints: usize, volume: bool) -> Vec<Entity> {
    let world = app.world_mut();
    let mut chain = Vec::new();
    let mut parent: Option<Entity> = None;
    for j in 0..joints {
        let offset = if j == 0 { Vec3::ZERO } else { Vec3::X * BONE };
        let mut e = world.spawn(Transform::from_translation(offset));
        if let Some(p) = parent {
            e.insert(ChildOf(p));
        }
        parent = Some(e.id());
        chain.push(e.id());
    }
    let heads: Vec<DVec3> = (0..joints).map(|j| DVec3::X * (j as f64 * BONE as f64)).collect();
    let body = (0..joints)
        .map(|j| SdfNode::capsule(heads[j], heads[j] + DVec3::X * BONE as f64, RADIUS))
        .reduce(|a, b| a.smooth_union(b, 0.03))
        .expect("at least one joint");
    let sdf = world.resource_mut::<Assets<Sdf>>().add(Sdf::new(body).expect("valid"));
    let shape = world.spawn(SdfShape(sdf)).id();
    let ibms: Vec<Mat4> = heads.iter().map(|h| Mat4::from_translation(-h.as_vec3())).collect();
    let parents: Vec<Option<usize>> = (0..joints).map(|j| j.checked_sub(1)).collect();
    let support = 0.2;
    let mut skin = SdfSkin::new(chain.clone(), ibms, &parents, SdfSkinWeights::Bones { support });
    if volume {
        let bones = skin.pose(&GlobalTransform::IDENTITY, &vec![GlobalTransform::IDENTITY; joints]).expect("skeleton");
        let span = joints as f64 * BONE as f64;
        let baked = WeightVolume::bake(DVec3::splat(-0.3), DVec3::new(span + 0.3, 0.3, 0.3), 96, |x| {
            bones.bone_weights(x).into_iter().map(|(j, w, _)| (j as u32, w)).collect()
        });
        skin.weights = SdfSkinWeights::Volume(Arc::new(baked));
    }
    world.spawn((skin, DeformerOf(shape)));
    chain
}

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
            let chain = spawn_snake(&mut app, joints, volume);
            app.update();
            let (mut skin_ms, mut hull_ms) = (Vec::new(), Vec::new());
            for frame in 0..FRAMES {
                for (j, &e) in chain.iter().enumerate().skip(1) {
                    let angle = 0.25 * ((frame as f32 * 0.3) + j as f32 * 0.5).sin();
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

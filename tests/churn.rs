//! Stress and churn in headless Bevy on lavapipe (issue 12): 200 objects
//! spawned, deformed and despawned over 1,000 frames with the target resized
//! every frame, then the GPU buffers the plugin holds counted against the
//! start (`NlstDiagnostics::gpu_buffers`, `gpu_bytes`); an asset reloaded
//! from a broken file keeps its last good shape.

mod support;

use bevy::camera::RenderTarget;
use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use bevy_nlst::prelude::*;
use nlst::glam::DVec3;
use support::app::{capture, headless_app, save, spawn_camera};

const OBJECTS: usize = 200;
const FRAMES: usize = 1000;

/// The frames to churn: `NLST_CHURN_FRAMES` overrides for experiments.
fn frames() -> usize {
    std::env::var("NLST_CHURN_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(FRAMES)
}

fn material(i: usize) -> SdfMaterial {
    let c = [Color::srgb(0.0, 1.0, 0.0), Color::srgb(1.0, 1.0, 0.0), Color::srgb(1.0, 0.0, 1.0)][i % 3];
    SdfMaterial { base_color: c, unlit: true, ..default() }
}

/// Slot `i` of a 20 × 10 grid facing the camera.
fn place(i: usize) -> Transform {
    Transform::from_xyz((i % 20) as f32 * 0.3 - 2.85, (i / 20) as f32 * 0.3 - 1.35, 0.0)
}

/// Spawns the object of slot `i` (every fourth with a grab), returns it.
fn spawn(app: &mut App, shapes: &[Handle<Sdf>], i: usize) -> Entity {
    let shape = app.world_mut().spawn((SdfShape(shapes[i % shapes.len()].clone()), material(i), place(i))).id();
    if i.is_multiple_of(4) {
        let grab = Kelvinlet::grab(DVec3::ZERO, 0.08, DVec3::new(0.0, 0.04, 0.0));
        app.world_mut().spawn((SdfDeformer::new(Deformer::Kelvinlet(grab), 0), DeformerOf(shape)));
    }
    shape
}

fn object_pixels(image: &Image) -> usize {
    image.data.as_ref().unwrap().chunks_exact(4).filter(|p| p[..3] != [0, 0, 255]).count()
}

fn memory(app: &App) -> (usize, u64) {
    let d = app.world().resource::<NlstDiagnostics>();
    (d.gpu_buffers, d.gpu_bytes)
}

#[test]
fn churn_of_200_objects_for_1000_frames_keeps_gpu_memory_steady() {
    let mut app = headless_app();
    let mut sdfs = app.world_mut().resource_mut::<Assets<Sdf>>();
    let shapes = [
        sdfs.add(Sdf::new(SdfNode::sphere(0.12)).unwrap()),
        sdfs.add(Sdf::new(SdfNode::cuboid(DVec3::splat(0.09))).unwrap()),
        sdfs.add(Sdf::new(SdfNode::torus(0.1, 0.035)).unwrap()),
    ];
    let (camera, image) =
        spawn_camera(&mut app, 64, 48, Vec3::new(0.0, 0.0, 7.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    let mut slots: Vec<Entity> = (0..OBJECTS).map(|i| spawn(&mut app, &shapes, i)).collect();
    let first = capture(&mut app, &image, 6);
    save(&first, concat!(env!("CARGO_TARGET_TMPDIR"), "/churn_before.png"));
    let drawn = object_pixels(&first);
    let before = memory(&app);
    assert!(drawn > 600, "the objects cover {drawn} pixels");
    // Each deformed object (every fourth) holds five buffers of its own; the
    // rigid ones of each shape share one upload of five (docs/design.md,
    // "Shared hulls").
    let counted = 5 * OBJECTS.div_ceil(4) + 5 * shapes.len();
    assert!(before.0 >= counted, "{before:?}: every object's buffers are counted (at least {counted})");

    let started = std::time::Instant::now();
    let mut grabs = 0;
    let frames = frames();
    let (mut hull_ms, mut render_ms) = (0.0, 0.0);
    for frame in 0..frames {
        // Two objects despawned and respawned in their slots (their deformers
        // go with them: DeformerOf is a relationship).
        for k in 0..2 {
            let i = (frame * 2 + k) % OBJECTS;
            app.world_mut().entity_mut(slots[i]).despawn();
            slots[i] = spawn(&mut app, &shapes, i);
        }
        // Every grab changes its pull.
        let pull = 0.04 * (frame as f64 * 0.1).sin();
        let mut query = app.world_mut().query::<&mut SdfDeformer>();
        for mut d in query.iter_mut(app.world_mut()) {
            if let Deformer::Kelvinlet(k) = &mut d.deformer {
                *k = Kelvinlet::grab(DVec3::ZERO, 0.08, DVec3::new(pull, 0.04, 0.0));
                grabs += 1;
            }
        }
        // A new target size every frame, 1×1 among them.
        let (w, h) = [(64, 48), (33, 17), (1, 1), (80, 20)][frame % 4];
        let target = app.world_mut().resource_mut::<Assets<Image>>().add(Image::new_target_texture(
            w,
            h,
            TextureFormat::Rgba8UnormSrgb,
            None,
        ));
        app.world_mut().entity_mut(camera).insert(RenderTarget::Image(target.into()));
        app.update();
        let d = app.world().resource::<NlstDiagnostics>();
        (hull_ms, render_ms) = (hull_ms + d.hull_update_ms, render_ms + d.render_cpu_ms);
    }
    // The scene as it began: every grab back to its first pull, every object
    // respawned (hull detail follows the pose at spawn), so the GPU memory
    // must be what it was.
    let mut query = app.world_mut().query::<&mut SdfDeformer>();
    for mut d in query.iter_mut(app.world_mut()) {
        d.deformer = Deformer::Kelvinlet(Kelvinlet::grab(DVec3::ZERO, 0.08, DVec3::new(0.0, 0.04, 0.0)));
    }
    for (i, slot) in slots.iter_mut().enumerate() {
        app.world_mut().entity_mut(*slot).despawn();
        *slot = spawn(&mut app, &shapes, i);
    }
    let churn_s = started.elapsed().as_secs_f64();
    app.world_mut().entity_mut(camera).insert(RenderTarget::Image(image.clone().into()));
    let last = capture(&mut app, &image, 6);
    save(&last, concat!(env!("CARGO_TARGET_TMPDIR"), "/churn_after.png"));
    let after = memory(&app);
    println!(
        "churn: {OBJECTS} objects, {frames} frames in {churn_s:.1} s ({:.1} ms/frame: hull update {:.1} ms, \
         render CPU {:.1} ms), {} respawns, {grabs} grab updates; GPU buffers before {} ({} bytes), after {} ({} bytes)",
        churn_s * 1e3 / frames as f64,
        hull_ms / frames as f64,
        render_ms / frames as f64,
        2 * frames,
        before.0,
        before.1,
        after.0,
        after.1
    );
    assert_eq!(after, before, "the plugin's GPU buffers must not grow with churn");
    assert_eq!(object_pixels(&last), drawn, "the same objects are drawn after the churn");
    assert_eq!(app.world_mut().query::<&SdfShape>().iter(app.world()).count(), OBJECTS);
}

#[test]
fn churn_reload_of_a_broken_file_keeps_the_last_good_shape() {
    // The asset file changes to a broken one and is reloaded: the load fails
    // with the error's location, and the object keeps drawing the last good
    // shape; fixed again, it reloads.
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("churn_assets");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("swap.sdf.ron");
    std::fs::write(&file, "Sphere(radius: 0.8)").unwrap();
    let mut app = App::new();
    let plugins = bevy_nlst::headless::headless_default_plugins()
        .disable::<bevy::log::LogPlugin>()
        .set(AssetPlugin { file_path: dir.display().to_string(), ..default() });
    app.add_plugins(plugins).add_plugins(NlstPlugin);
    app.finish();
    app.cleanup();
    let server = app.world().resource::<AssetServer>().clone();
    let handle: Handle<Sdf> = server.load("swap.sdf.ron");
    app.world_mut().spawn((SdfShape(handle.clone()), material(0)));
    let (_, image) =
        spawn_camera(&mut app, 48, 48, Vec3::new(0.0, 0.0, 4.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    for _ in 0..100 {
        app.update();
        if server.is_loaded(&handle) {
            break;
        }
    }
    let good = object_pixels(&capture(&mut app, &image, 4));
    assert!(good > 300, "the sphere covers {good} pixels");

    std::fs::write(&file, "Sphere(radius: -1.0)").unwrap();
    server.reload("swap.sdf.ron");
    let mut message = String::new();
    for _ in 0..100 {
        app.update();
        if let bevy::asset::LoadState::Failed(e) = server.load_state(&handle) {
            message = e.to_string();
            break;
        }
    }
    assert!(message.contains("Sphere.radius"), "the failed reload names the field: `{message}`");
    assert_eq!(object_pixels(&capture(&mut app, &image, 2)), good, "the last good shape keeps drawing");

    std::fs::write(&file, "Sphere(radius: 0.4)").unwrap();
    server.reload("swap.sdf.ron");
    let mut smaller = good;
    for _ in 0..100 {
        smaller = object_pixels(&capture(&mut app, &image, 1));
        if smaller < good {
            break;
        }
    }
    assert!(smaller * 2 < good, "the fixed file reloads: {smaller} vs {good} pixels");
}

#[test]
fn churn_camera_inside_an_object_draws_a_finite_frame() {
    // The eye inside a grabbed sphere: the ray starts in the hull and in the
    // solid. The frame must be finite (an HDR target shows NaN and Inf), and
    // lit, as the CPU's NLST says: every ray hits where it starts.
    const N: u32 = 32;
    let mut app = headless_app();
    let sphere = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(1.0)).unwrap());
    let shape = app
        .world_mut()
        .spawn((SdfShape(sphere), SdfMaterial { base_color: Color::WHITE, unlit: true, ..default() }))
        .id();
    let grab = Kelvinlet::grab(DVec3::new(0.0, 0.5, 0.0), 0.4, DVec3::new(0.0, 0.2, 0.0));
    app.world_mut().spawn((SdfDeformer::new(Deformer::Kelvinlet(grab), 0), DeformerOf(shape)));
    for (eye, target) in
        [(Vec3::new(0.0, 0.0, 0.2), Vec3::NEG_Z), (Vec3::new(0.1, -0.3, 0.0), Vec3::new(1.0, 0.0, 0.0))]
    {
        let (camera, image) = spawn_camera(&mut app, N, N, eye, target, TextureFormat::Rgba16Float);
        app.world_mut().entity_mut(camera).insert(bevy::camera::Hdr);
        let shot = capture(&mut app, &image, 2);
        app.world_mut().entity_mut(camera).despawn();
        let values: Vec<u16> =
            shot.data.as_ref().unwrap().chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect();
        assert!(values.iter().all(|&v| v & 0x7c00 != 0x7c00), "NaN or Inf with the eye at {eye}");
        // White (the object) rather than the blue clear colour.
        let white = values.chunks_exact(4).filter(|p| p[0] > 0x3800 && p[1] > 0x3800).count();
        println!("eye inside at {eye}: {white} of {} pixels show the object", N * N);
        assert_eq!(white, (N * N) as usize, "with the eye at {eye} every ray starts in the solid");
    }
}

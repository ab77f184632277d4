//! The cheap paths of a frame, in headless Bevy on lavapipe: a rigid move
//! rebuilds nothing and re-encodes nothing, a moving effector only re-encodes
//! the stack (the GPU re-deforms the hull), and both images still match the
//! CPU tracer pixel for pixel.

mod support;

use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use bevy_nlst::SETTLE_FRAMES;
use bevy_nlst::prelude::*;
use nlst::frame::{Camera as CoreCamera, Frame};
use nlst::glam::{DAffine3, DVec3};
use nlst::hull::{DeformedHull, RestHull};
use nlst::trace::{Method, Outcome, Placement, TraceTarget};
use support::app::{capture, headless_app, pixel, save, spawn_camera, update_until_meshed};

const N: u32 = 96;
const EYE: Vec3 = Vec3::new(0.5, 1.0, 4.5);
const TARGET: Vec3 = Vec3::new(0.1, 0.3, 0.0);

fn load_scene(name: &str) -> nlst::scene::Scene {
    nlst::scene::Scene::load(format!("{}/crates/nlst/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// The share of pixels where the GPU image (green = SDF) and the CPU frame
/// disagree on whether the object is there, in percent.
fn mask_difference(image: &Image, cpu: &Frame) -> f64 {
    let mut differ = 0;
    for y in 0..N {
        for x in 0..N {
            let gpu = pixel(image, x, y)[..3] == [0, 255, 0];
            let hit = cpu.pixels[(y * N + x) as usize].outcome == Outcome::Hit;
            differ += usize::from(gpu != hit);
        }
    }
    100.0 * differ as f64 / (N * N) as f64
}

fn hits(cpu: &Frame) -> usize {
    cpu.pixels.iter().filter(|p| p.outcome == Outcome::Hit).count()
}

/// The grabbed sphere in Bevy: its shape, unlit green, and its Kelvinlet layer.
fn spawn(app: &mut App, scene: &nlst::scene::Scene) -> (Entity, Entity) {
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(scene.shape.clone()).unwrap());
    let material = SdfMaterial { base_color: Color::srgb(0.0, 1.0, 0.0), unlit: true, ..default() };
    let shape = app.world_mut().spawn((SdfShape(sdf), material)).id();
    let layer = scene.deformations.layers[0].clone();
    let deformer = app.world_mut().spawn((SdfDeformer::new(layer, 0), DeformerOf(shape))).id();
    (shape, deformer)
}

/// The CPU's NLST of `scene`'s shape under `stack`, placed by `placement`, seen
/// by the test camera (Bevy's default 45° field of view).
fn cpu_frame(scene: &nlst::scene::Scene, stack: &nlst::deform::DeformStack, placement: &Placement) -> Frame {
    let sdf = nlst::sdf::SdfProgram::compile(&scene.shape).unwrap();
    let rest = RestHull::build(&sdf, &scene.hull).unwrap();
    let hull = DeformedHull::new(&rest, stack, &scene.hull);
    let undeformed = DeformedHull::new(&rest, &nlst::deform::DeformStack::default(), &scene.hull);
    let target = TraceTarget { sdf: &sdf, deformation: stack, hull: &hull, rest_hull: &undeformed };
    let camera = CoreCamera { fov_y_degrees: 45.0, ..CoreCamera::look_at(EYE.as_dvec3(), TARGET.as_dvec3()) };
    Frame::render_placed(&target, placement, &camera, N, N, Method::Nlst, &scene.trace)
}

/// `spawn` of the scene `name` in a headless app, with the test camera:
/// the scene, the app, the shape, its layer and the camera's image.
fn setup(name: &str) -> (nlst::scene::Scene, App, Entity, Entity, Handle<Image>) {
    let scene = load_scene(name);
    let mut app = headless_app();
    let (shape, deformer) = spawn(&mut app, &scene);
    let (_, image) = spawn_camera(&mut app, N, N, EYE, TARGET, TextureFormat::Rgba8UnormSrgb);
    (scene, app, shape, deformer, image)
}

/// Twists the twist scene's layer `deformer` further (rate -1.2): the new stack.
fn twist_further(app: &mut App, scene: &nlst::scene::Scene, deformer: Entity) -> nlst::deform::DeformStack {
    let mut stack = scene.deformations.clone();
    let Deformer::Twist(t) = &mut stack.layers[0] else { panic!("a twist scene") };
    t.rate = -1.2;
    app.world_mut().get_mut::<SdfDeformer>(deformer).unwrap().deformer = stack.layers[0].clone();
    stack
}

fn generations(app: &App, shape: Entity) -> (u64, u64) {
    let hull = app.world().get::<ComputedSdfHull>(shape).unwrap();
    (hull.generation(), hull.stack_generation())
}

#[test]
fn a_rigid_move_rebuilds_no_hull_and_still_matches_the_cpu() {
    let (scene, mut app, shape, _, image) = setup("grabbed_sphere");
    let before = capture(&mut app, &image, 4);
    let still = cpu_frame(&scene, &scene.deformations, &Placement::IDENTITY);
    let built = generations(&app, shape);
    assert!(built.0 > 0);
    let moved = Transform::from_xyz(0.3, -0.4, -0.5).with_rotation(Quat::from_euler(EulerRot::YXZ, 0.8, 0.3, -0.2));
    *app.world_mut().get_mut::<Transform>(shape).unwrap() = moved;
    let after = capture(&mut app, &image, 4);
    save(&after, concat!(env!("CARGO_TARGET_TMPDIR"), "/frame_budget_moved.png"));
    assert_eq!(generations(&app, shape), built, "a rigid move re-encodes nothing");
    let placement = Placement {
        world_from_object: DAffine3::from_cols_array(&moved.compute_affine().to_cols_array().map(f64::from)),
    };
    let cpu = cpu_frame(&scene, &scene.deformations, &placement);
    let (d_before, d_after) = (mask_difference(&before, &still), mask_difference(&after, &cpu));
    println!("GPU vs CPU masks differ on {d_before:.3}% before the move, {d_after:.3}% after it");
    assert!(hits(&cpu) > 1000 && hits(&still) > 1000, "on screen");
    assert!(d_before <= 0.5 && d_after <= 0.5);
    // Negative control: the moved image is not the unmoved CPU frame.
    assert!(mask_difference(&after, &still) > 5.0);
}

#[test]
fn a_moving_effector_re_deforms_the_hull_on_the_gpu_and_matches_the_cpu() {
    let (scene, mut app, shape, deformer, image) = setup("grabbed_sphere");
    capture(&mut app, &image, 4);
    let built = generations(&app, shape);
    let mut stack = scene.deformations.clone();
    let Deformer::Kelvinlet(k) = &mut stack.layers[0] else { panic!("a Kelvinlet scene") };
    k.brush = KelvinletBrush::Grab { displacement: DVec3::new(-0.5, 0.7, 0.2) };
    app.world_mut().get_mut::<SdfDeformer>(deformer).unwrap().deformer = stack.layers[0].clone();
    let after = capture(&mut app, &image, 4);
    save(&after, concat!(env!("CARGO_TARGET_TMPDIR"), "/frame_budget_effector.png"));
    let now = generations(&app, shape);
    assert_eq!(now.0, built.0, "the same layers keep their hull triangles");
    assert!(now.1 > built.1, "the new parameters were encoded");
    let cpu = cpu_frame(&scene, &stack, &Placement::IDENTITY);
    let old = cpu_frame(&scene, &scene.deformations, &Placement::IDENTITY);
    let d = mask_difference(&after, &cpu);
    println!("after the effector moved: GPU vs CPU masks differ on {d:.3}%");
    assert!(hits(&cpu) > 1000);
    assert!(d <= 0.5, "the GPU-deformed hull draws the new pose");
    assert!(mask_difference(&after, &old) > 1.0, "and the pose did change the image");
}

/// Three rigid copies of the grabbed sphere's shape in a row above one with
/// its Kelvinlet layer: all of one asset (`shared`) or each of its own.
fn spawn_instances(app: &mut App, scene: &nlst::scene::Scene, shared: bool) -> Vec<Entity> {
    let material = SdfMaterial { base_color: Color::srgb(0.0, 1.0, 0.0), unlit: true, ..default() };
    let one = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(scene.shape.clone()).unwrap());
    let mut shapes = Vec::new();
    for (k, at) in
        [Vec3::new(-0.9, 0.9, 0.0), Vec3::new(0.0, 0.9, 0.0), Vec3::new(0.9, 0.9, 0.0), Vec3::new(0.0, -0.3, 0.0)]
            .into_iter()
            .enumerate()
    {
        let sdf = match shared {
            true => one.clone(),
            false => app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(scene.shape.clone()).unwrap()),
        };
        let placed = Transform::from_translation(at).with_scale(Vec3::splat(0.35));
        let shape = app.world_mut().spawn((SdfShape(sdf), material.clone(), placed)).id();
        if k == 3 {
            app.world_mut().spawn((SdfDeformer::new(scene.deformations.layers[0].clone(), 0), DeformerOf(shape)));
        }
        shapes.push(shape);
    }
    shapes
}

#[test]
fn instances_of_one_shape_mesh_it_once_and_draw_what_separate_assets_draw() {
    let scene = load_scene("grabbed_sphere");
    let diagnostics = |app: &App| app.world().resource::<NlstDiagnostics>().clone();
    let (mut images, mut buffers) = (Vec::new(), Vec::new());
    for shared in [true, false] {
        let mut app = headless_app();
        let (_, image) = spawn_camera(&mut app, N, N, EYE, TARGET, TextureFormat::Rgba8UnormSrgb);
        app.update();
        let shapes = spawn_instances(&mut app, &scene, shared);
        let (rebuilt, rest_hulls_built) = update_until_meshed(&mut app);
        let d = diagnostics(&app);
        assert_eq!(rebuilt, 4, "every object gets its hull");
        // Shared: one rest hull for the four; each asset of its own: four.
        let meshed = if shared { 1 } else { 4 };
        assert_eq!((rest_hulls_built, d.shared_hulls), (meshed, meshed), "shared: {shared}");
        let rigid: Vec<usize> =
            shapes[..3].iter().map(|&e| app.world().get::<ComputedSdfHull>(e).unwrap().triangle_count()).collect();
        assert!(rigid.iter().all(|&t| t > 0 && t == rigid[0]), "the same decimated hull: {rigid:?}");
        let drawn = capture(&mut app, &image, 4);
        buffers.push(diagnostics(&app).gpu_buffers);
        if shared {
            save(&drawn, concat!(env!("CARGO_TARGET_TMPDIR"), "/frame_budget_instances.png"));
            // A changed asset: meshed again, once, for all four.
            let id = app.world().get::<SdfShape>(shapes[0]).unwrap().0.id();
            let bigger = Sdf::new(SdfNode::sphere(1.2)).unwrap();
            *app.world_mut().resource_mut::<Assets<Sdf>>().get_mut(id).unwrap() = bigger;
            app.update();
            let d = diagnostics(&app);
            assert_eq!((d.hulls_rebuilt, d.rest_hulls_built, d.shared_hulls), (4, 1, 1));
            let changed = capture(&mut app, &image, 4);
            let grown = green(&changed) as f64 / green(&drawn) as f64;
            assert!(grown > 1.2, "the new shape is drawn (green pixels ×{grown:.2})");
            // The last object gone, the hull goes too.
            for e in shapes {
                app.world_mut().despawn(e);
            }
            app.update();
            assert_eq!(diagnostics(&app).shared_hulls, 0);
        }
        images.push(drawn);
    }
    let (shared, separate) = (&images[0], &images[1]);
    let differ = (0..N * N).filter(|&i| pixel(shared, i % N, i / N) != pixel(separate, i % N, i / N)).count();
    println!("shared vs separate assets: {differ} of {} pixels differ; {} green", N * N, green(shared));
    assert!(green(shared) > 800, "all four on screen");
    assert_eq!(differ, 0, "sharing the hulls changes nothing drawn");
    // The three rigid instances upload the shape's five buffers once.
    assert_eq!(buffers[1] - buffers[0], 2 * 5, "GPU buffers shared vs separate: {buffers:?}");
}

fn green(image: &Image) -> usize {
    (0..N * N).filter(|&i| pixel(image, i % N, i / N)[..3] == [0, 255, 0]).count()
}

#[test]
fn a_settled_object_takes_coarse_triangles_and_gives_them_up_when_it_moves() {
    // The twisted bar held still for SETTLE_FRAMES: its triangles are chosen
    // again for that pose alone (no edge split for being long), off the main
    // thread, and it still draws what the CPU draws; twisted further, it
    // takes back the triangles it moved with in that frame, and draws the
    // new pose.
    let (scene, mut app, shape, deformer, image) = setup("twisted_bar");
    capture(&mut app, &image, 4);
    let moving = app.world().get::<ComputedSdfHull>(shape).unwrap().triangle_count();
    let built = generations(&app, shape);
    let gpu_buffers = |app: &App| app.world().resource::<NlstDiagnostics>().gpu_buffers;
    let moving_buffers = gpu_buffers(&app);
    assert!(!app.world().get::<ComputedSdfHull>(shape).unwrap().is_settled());
    // Settling starts on the frame the object has held still for
    // SETTLE_FRAMES, and the object draws its moving triangles until the
    // build is done.
    let mut frames = 0;
    while app.world().resource::<NlstDiagnostics>().hulls_settling == 0 {
        assert!(frames <= SETTLE_FRAMES + 1, "no settling build started after {frames} frames");
        assert_eq!(generations(&app, shape), built, "nothing rebuilt on the main thread");
        app.update();
        frames += 1;
    }
    let mut waited = 0;
    while !app.world().get::<ComputedSdfHull>(shape).unwrap().is_settled() {
        assert!(waited < 1000, "the settling build never finished");
        std::thread::sleep(std::time::Duration::from_millis(5));
        app.update();
        waited += 1;
    }
    let d = app.world().resource::<NlstDiagnostics>();
    println!(
        "settling started after {frames} frames, swapped in {waited} frames later ({:.2} ms off the main thread)",
        d.background_build_ms
    );
    assert!(d.hulls_settled == 1 && d.hulls_settling == 0 && d.background_build_ms > 0.0);
    let settled = capture(&mut app, &image, 4);
    save(&settled, concat!(env!("CARGO_TARGET_TMPDIR"), "/frame_budget_settled.png"));
    // The buffers of the triangles it moved with are kept for its next move.
    let settled_buffers = gpu_buffers(&app);
    let hull = app.world().get::<ComputedSdfHull>(shape).unwrap();
    let coarse = hull.triangle_count();
    println!("the twisted bar: {moving} triangles moving, {coarse} settled");
    assert!(hull.is_settled() && hull.generation() == built.0 + 1, "settled once");
    assert!(coarse > 0 && coarse < moving, "{coarse} settled triangles against {moving}");
    let cpu = cpu_frame(&scene, &scene.deformations, &Placement::IDENTITY);
    let d = mask_difference(&settled, &cpu);
    println!("settled: GPU vs CPU masks differ on {d:.3}%");
    assert!(hits(&cpu) > 1000 && d <= 0.5, "{d}% differ");
    // Twisted further: the triangles it moved with again, in the frame of
    // the change, without choosing them anew.
    let stack = twist_further(&mut app, &scene, deformer);
    app.update();
    let hull = app.world().get::<ComputedSdfHull>(shape).unwrap();
    assert!(!hull.is_settled() && hull.triangle_count() == moving, "{} triangles", hull.triangle_count());
    assert_eq!(hull.generation(), built.0 + 2);
    assert_eq!(app.world().resource::<NlstDiagnostics>().hulls_rebuilt, 0, "taken back, not chosen again");
    let moved = capture(&mut app, &image, 4);
    let cpu_moved = cpu_frame(&scene, &stack, &Placement::IDENTITY);
    let (d, control) = (mask_difference(&moved, &cpu_moved), mask_difference(&moved, &cpu));
    println!("twisted further: GPU vs CPU masks differ on {d:.3}% (against the old pose {control:.3}%)");
    assert!(d <= 0.5 && control > 1.0);
    // Those buffers (a deformed object's five and its previous stack, for
    // motion vectors) taken back, the settled ones let go.
    let buffers = [moving_buffers, settled_buffers, gpu_buffers(&app)];
    println!("GPU buffers moving, settled, moving again: {buffers:?}");
    assert!(buffers[1] == buffers[0] + 6 && buffers[2] == buffers[0], "{buffers:?}");
}

#[test]
fn objects_whose_layers_change_in_one_frame_each_get_their_own_triangles() {
    // Layered objects rebuilt in one frame choose their triangles in
    // parallel on the compute task pool: each must get the hull it gets
    // alone, however the pool orders the work.
    let names = ["twisted_bar", "grabbed_sphere", "pinched_torus", "twisted_bar"];
    let scenes: Vec<_> = names.iter().map(|n| load_scene(n)).collect();
    let built = |app: &mut App, shapes: &[Entity]| {
        update_until_meshed(app);
        shapes.iter().map(|&e| app.world().get::<ComputedSdfHull>(e).unwrap().triangle_count()).collect::<Vec<_>>()
    };
    let alone: Vec<usize> = scenes
        .iter()
        .map(|scene| {
            let mut app = headless_app();
            let (shape, _) = spawn(&mut app, scene);
            built(&mut app, &[shape])[0]
        })
        .collect();
    // Meshed in the frame they are spawned, so that all four choose their
    // triangles in that frame.
    let mut app = headless_app();
    app.world_mut().resource_mut::<NlstSettings>().build_hulls_in_background = false;
    let shapes: Vec<Entity> = scenes.iter().map(|scene| spawn(&mut app, scene).0).collect();
    app.update();
    assert_eq!(app.world().resource::<NlstDiagnostics>().hulls_rebuilt, 4, "all four in one frame");
    let together = built(&mut app, &shapes);
    println!("triangles alone {alone:?}, spawned together {together:?}");
    assert!(alone[0] != alone[1] && alone[1] != alone[2], "scenes whose hulls differ: {alone:?}");
    assert_eq!(together, alone);
}

#[test]
fn a_new_layered_object_is_built_off_the_main_thread_and_drawn_in_its_latest_pose() {
    // A twisted bar spawned into a scene that already draws its shape: its
    // first triangles are chosen on the async compute pool, and twisted
    // further before they are done, it is drawn in the new pose from the
    // frame after they are taken.
    let (scene, mut app, first, _, image) = setup("twisted_bar");
    capture(&mut app, &image, 4);
    // The first one goes in the frame the new one comes: its shape's hulls
    // are still held then.
    let sdf = app.world().get::<SdfShape>(first).unwrap().0.clone();
    app.world_mut().despawn(first);
    let material = SdfMaterial { base_color: Color::srgb(0.0, 1.0, 0.0), unlit: true, ..default() };
    let shape = app.world_mut().spawn((SdfShape(sdf), material)).id();
    let layer =
        app.world_mut().spawn((SdfDeformer::new(scene.deformations.layers[0].clone(), 0), DeformerOf(shape))).id();
    app.update();
    let d = app.world().resource::<NlstDiagnostics>().clone();
    assert_eq!((d.objects_waiting, d.hulls_rebuilt, d.rest_hulls_built), (1, 0, 0), "its first build under way");
    assert_eq!(app.world().get::<ComputedSdfHull>(shape).unwrap().generation(), 0);
    let stack = twist_further(&mut app, &scene, layer);
    update_until_meshed(&mut app);
    let built = generations(&app, shape);
    assert_eq!(built.0, 1, "built once");
    app.update();
    assert_eq!(generations(&app, shape), (1, built.1 + 1), "posed anew the frame after, not rebuilt");
    let shot = capture(&mut app, &image, 4);
    let now = cpu_frame(&scene, &stack, &Placement::IDENTITY);
    let before = cpu_frame(&scene, &scene.deformations, &Placement::IDENTITY);
    let (d, control) = (mask_difference(&shot, &now), mask_difference(&shot, &before));
    println!(
        "a new object twisted while it was built: GPU vs CPU masks differ on {d:.3}% (against the first pose {control:.3}%)"
    );
    assert!(hits(&now) > 1000 && d <= 0.5 && control > 1.0, "{d}% and {control}%");
}

#[test]
fn settled_builds_are_swapped_in_a_few_a_frame() {
    // Twenty twisted bars of one shape settle in one frame; their builds all
    // done, at most sixteen are swapped in a frame (each is an upload in the
    // render world), the rest in the next.
    let scene = load_scene("twisted_bar");
    let mut app = headless_app();
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(scene.shape.clone()).unwrap());
    let (shapes, layers): (Vec<Entity>, Vec<Entity>) = (0..20)
        .map(|_| {
            let shape = app.world_mut().spawn(SdfShape(sdf.clone())).id();
            let layer = SdfDeformer::new(scene.deformations.layers[0].clone(), 0);
            (shape, app.world_mut().spawn((layer, DeformerOf(shape))).id())
        })
        .unzip();
    update_until_meshed(&mut app);
    // Their first builds finish on the pool in different frames: twisted
    // again together, they all hold still from the same frame on.
    for &layer in &layers {
        twist_further(&mut app, &scene, layer);
    }
    app.update();
    let diagnostics = |app: &App| app.world().resource::<NlstDiagnostics>().clone();
    for _ in 0..=SETTLE_FRAMES + 1 {
        if diagnostics(&app).hulls_settling > 0 {
            break;
        }
        app.update();
    }
    assert_eq!(diagnostics(&app).hulls_settling, 20, "all twenty start settling in one frame");
    // Time for the pool to finish all twenty (about 0.1 to 0.5 s here).
    std::thread::sleep(std::time::Duration::from_secs(3));
    let mut swapped = Vec::new();
    while swapped.iter().sum::<usize>() < 20 {
        assert!(swapped.len() < 1000, "settling never finished: {swapped:?}");
        app.update();
        swapped.push(diagnostics(&app).hulls_settled);
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    println!("settled builds swapped in, frame by frame: {swapped:?}");
    assert!(swapped.iter().all(|&n| n <= 16), "{swapped:?}");
    assert!(shapes.iter().all(|&e| app.world().get::<ComputedSdfHull>(e).unwrap().is_settled()));
}

#[test]
fn a_settling_build_is_dropped_when_the_object_moves_before_it_is_done() {
    // The twisted bar held still until its settling build starts, then
    // twisted in the next frame: the build is dropped in that frame, the
    // object keeps the triangles it moved with, and it settles again only
    // after holding still for SETTLE_FRAMES more.
    let (scene, mut app, shape, deformer, image) = setup("twisted_bar");
    capture(&mut app, &image, 4);
    let moving = app.world().get::<ComputedSdfHull>(shape).unwrap().triangle_count();
    let built = generations(&app, shape);
    for _ in 0..=SETTLE_FRAMES + 1 {
        if app.world().resource::<NlstDiagnostics>().hulls_settling > 0 {
            break;
        }
        app.update();
    }
    assert_eq!(app.world().resource::<NlstDiagnostics>().hulls_settling, 1, "a settling build under way");
    let stack = twist_further(&mut app, &scene, deformer);
    app.update();
    let d = app.world().resource::<NlstDiagnostics>();
    assert!(d.hulls_settling == 0 && d.hulls_settled == 0, "the build for the old pose dropped");
    let hull = app.world().get::<ComputedSdfHull>(shape).unwrap();
    assert!(!hull.is_settled() && hull.triangle_count() == moving && hull.generation() == built.0);
    // Still for most of SETTLE_FRAMES again: nothing settles.
    for _ in 0..SETTLE_FRAMES - 2 {
        app.update();
        let d = app.world().resource::<NlstDiagnostics>();
        assert!(d.hulls_settling == 0 && d.hulls_settled == 0);
    }
    let moved = capture(&mut app, &image, 4);
    let cpu_moved = cpu_frame(&scene, &stack, &Placement::IDENTITY);
    let d = mask_difference(&moved, &cpu_moved);
    println!("twisted while settling: GPU vs CPU masks differ on {d:.3}%");
    assert!(hits(&cpu_moved) > 1000 && d <= 0.5, "{d}% differ");
}

/// An object of the churn test: which shape slot it draws, and its twist
/// layer's entity and rate, if it has one.
struct Churned {
    shape: Entity,
    slot: usize,
    twist: Option<(Entity, f64)>,
}

/// A twist about the y axis through the origin, as a layer of order 0.
fn twist(rate: f64) -> SdfDeformer {
    SdfDeformer::new(Deformer::Twist(nlst::deform::TwistWarp { origin: DVec3::ZERO, axis: DVec3::Y, rate }), 0)
}

/// Updates until nothing waits and every layered object has settled: each
/// object's triangle count and whether it settled, in `objects`' order.
fn built_and_settled(app: &mut App, objects: &[Churned]) -> Vec<(usize, bool)> {
    update_until_meshed(app);
    let hulls = |app: &App| -> Vec<(usize, bool)> {
        let hull = |o: &Churned| app.world().get::<ComputedSdfHull>(o.shape).unwrap();
        objects.iter().map(|o| (hull(o).triangle_count(), hull(o).is_settled())).collect()
    };
    for _ in 0..2000 {
        let d = app.world().resource::<NlstDiagnostics>().clone();
        let settled = hulls(app).iter().zip(objects).all(|((_, s), o)| *s == o.twist.is_some());
        if settled && d.hulls_settling == 0 && d.objects_waiting == 0 {
            return hulls(app);
        }
        app.update();
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    panic!("the churned objects never settled: {:?}", hulls(app));
}

/// The churn test's shapes, in three slots, each one of two variants: of
/// the same bounds (so the same hull settings) in the first and last slot,
/// a larger one in the middle slot.
fn churn_shapes(other: [bool; 3]) -> [SdfNode; 3] {
    let column = DVec3::new(0.3, 0.7, 0.3);
    [
        if other[0] { SdfNode::cuboid(DVec3::splat(0.5)) } else { SdfNode::sphere(0.5) },
        if other[1] { SdfNode::torus(0.78, 0.26) } else { SdfNode::torus(0.6, 0.2) },
        if other[2] { SdfNode::cuboid(column) } else { SdfNode::rounded_box(column, 0.05) },
    ]
}

/// What the churn test's world holds besides its objects.
struct Churn {
    rng: rand::rngs::SmallRng,
    handles: Vec<Handle<Sdf>>,
    /// Which variant each slot holds.
    other: [bool; 3],
    detail: f32,
    objects: Vec<Churned>,
    /// How often each kind of change was made.
    counts: [usize; 8],
    image: Handle<Image>,
}

impl Churn {
    /// One to three random changes, then a frame.
    fn frame(&mut self, app: &mut App) {
        use rand::Rng;
        for _ in 0..self.rng.random_range(1..=3) {
            let world = app.world_mut();
            let action = if self.objects.len() < 4 { 0 } else { self.rng.random_range(0..8) };
            self.counts[action] += 1;
            let (rng, objects) = (&mut self.rng, &mut self.objects);
            let pick = rng.random_range(0..objects.len().max(1));
            match action {
                // A new object, twisted or not.
                0 => {
                    let slot = rng.random_range(0..3);
                    let at = Vec3::new(rng.random_range(-1.5..1.5), rng.random_range(-1.0..1.0), 0.0);
                    let shape =
                        world.spawn((SdfShape(self.handles[slot].clone()), Transform::from_translation(at))).id();
                    let twist = rng.random_bool(0.6).then(|| {
                        let rate = rng.random_range(-1.5..1.5);
                        (world.spawn((twist(rate), DeformerOf(shape))).id(), rate)
                    });
                    objects.push(Churned { shape, slot, twist });
                }
                1 => {
                    let gone = objects.swap_remove(pick);
                    if let Some((layer, _)) = gone.twist {
                        world.despawn(layer);
                    }
                    world.despawn(gone.shape);
                }
                2 => {
                    let o = &mut objects[pick];
                    o.slot = (o.slot + 1) % 3;
                    world.entity_mut(o.shape).insert(SdfShape(self.handles[o.slot].clone()));
                }
                // Twisted further, or given a twist.
                3 => {
                    let o = &mut objects[pick];
                    let rate = rng.random_range(-1.5..1.5);
                    match o.twist {
                        Some((layer, _)) => {
                            world.get_mut::<SdfDeformer>(layer).unwrap().deformer = twist(rate).deformer
                        }
                        None => o.twist = Some((world.spawn((twist(rate), DeformerOf(o.shape))).id(), 0.0)),
                    }
                    o.twist.as_mut().unwrap().1 = rate;
                }
                4 => {
                    if let Some((layer, _)) = objects[pick].twist.take() {
                        world.despawn(layer);
                    }
                }
                // A shape replaced in place (a sculpt, a reload).
                5 => {
                    let slot = rng.random_range(0..3);
                    self.other[slot] = !self.other[slot];
                    let node = churn_shapes(self.other)[slot].clone();
                    let id = self.handles[slot].id();
                    let _ = world.resource_mut::<Assets<Sdf>>().insert(id, Sdf::new(node).unwrap());
                }
                // Every shape meshed again at the other detail.
                6 => {
                    self.detail = if self.detail == 1.0 { 1.5 } else { 1.0 };
                    world.resource_mut::<NlstSettings>().hull_detail = self.detail;
                }
                _ => {
                    let mut transform = world.get_mut::<Transform>(objects[pick].shape).unwrap();
                    transform.rotate_y(0.4);
                }
            }
        }
        app.update();
        // The pool's builds finish in other frames from run to run.
        std::thread::sleep(std::time::Duration::from_micros(self.rng.random_range(0..3000)));
    }

    /// Twists about half the twisted objects further, in one frame.
    fn twist_some(&mut self, app: &mut App) {
        use rand::Rng;
        for o in &mut self.objects {
            if let Some((layer, rate)) = &mut o.twist
                && self.rng.random_bool(0.5)
            {
                *rate = self.rng.random_range(-1.5..1.5);
                app.world_mut().get_mut::<SdfDeformer>(*layer).unwrap().deformer = twist(*rate).deformer;
            }
        }
        app.update();
    }

    /// The triangles, the image and the count of shared hulls of the same
    /// objects spawned at once in a fresh app, with the shapes and hull
    /// detail as they are now.
    fn fresh(&self, app: &App) -> (Vec<(usize, bool)>, Image, usize) {
        let mut fresh = churn_app();
        fresh.world_mut().resource_mut::<NlstSettings>().hull_detail = self.detail;
        let (_, image) = spawn_camera(&mut fresh, N, N, EYE, TARGET, TextureFormat::Rgba8UnormSrgb);
        let nodes = churn_shapes(self.other);
        let handles: Vec<Handle<Sdf>> = nodes
            .into_iter()
            .map(|n| fresh.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(n).unwrap()))
            .collect();
        let again: Vec<Churned> = self
            .objects
            .iter()
            .map(|o| {
                let transform = *app.world().get::<Transform>(o.shape).unwrap();
                let shape = fresh.world_mut().spawn((SdfShape(handles[o.slot].clone()), transform)).id();
                let twist =
                    o.twist.map(|(_, rate)| (fresh.world_mut().spawn((twist(rate), DeformerOf(shape))).id(), rate));
                Churned { shape, slot: o.slot, twist }
            })
            .collect();
        let (hulls, drawn) = (built_and_settled(&mut fresh, &again), capture(&mut fresh, &image, 4));
        (hulls, drawn, fresh.world().resource::<NlstDiagnostics>().shared_hulls)
    }
}

/// A headless app with a light that draws every object with the
/// interpreter, so that two apps' images compare bit for bit whichever
/// specialised tracers each has compiled.
fn churn_app() -> App {
    let mut app = headless_app();
    app.world_mut().resource_mut::<NlstSettings>().specialise_programs = false;
    // Lit, so that a wrong normal shows as well as a wrong outline.
    let sun = Transform::from_xyz(1.0, 2.0, 3.0).looking_at(Vec3::ZERO, Vec3::Y);
    app.world_mut().spawn((DirectionalLight { illuminance: 3000.0, ..default() }, sun));
    app
}

#[test]
fn objects_churned_while_their_hulls_are_built_end_with_the_hulls_a_fresh_scene_gets() {
    // Objects spawned, despawned, given another shape, twisted, untwisted
    // and their shapes replaced, and the hull detail changed, while shapes
    // are meshed, first triangles chosen and settled ones built on the pool:
    // each time the churn stops and all is done, each object has the
    // triangles the same scene gets when spawned at once in a fresh app.
    use rand::SeedableRng;
    let mut app = churn_app();
    let (_, image) = spawn_camera(&mut app, N, N, EYE, TARGET, TextureFormat::Rgba8UnormSrgb);
    let handles = churn_shapes([false; 3])
        .into_iter()
        .map(|n| app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(n).unwrap()))
        .collect();
    let rng = rand::rngs::SmallRng::seed_from_u64(9);
    let mut churn = Churn { rng, handles, other: [false; 3], detail: 1.0, objects: Vec::new(), counts: [0; 8], image };
    for round in 0..3 {
        for _ in 0..25 {
            churn.frame(&mut app);
        }
        // Held still until settling builds are under way, then changed
        // again while they are.
        for _ in 0..=SETTLE_FRAMES + 1 {
            if app.world().resource::<NlstDiagnostics>().hulls_settling > 0 {
                break;
            }
            app.update();
        }
        churn.twist_some(&mut app);
        for _ in 0..10 {
            churn.frame(&mut app);
        }
        let churned = built_and_settled(&mut app, &churn.objects);
        let drawn = capture(&mut app, &churn.image, 4);
        save(&drawn, concat!(env!("CARGO_TARGET_TMPDIR"), "/frame_budget_churn.png"));
        let (fresh, fresh_drawn, fresh_shared) = churn.fresh(&app);
        let differ = (0..N * N).filter(|&i| pixel(&drawn, i % N, i / N) != pixel(&fresh_drawn, i % N, i / N)).count();
        let background = pixel(&drawn, 0, 0);
        let covered = (0..N * N).filter(|&i| pixel(&drawn, i % N, i / N) != background).count();
        println!(
            "round {round}: {} objects on {covered} pixels, {differ} pixels unlike the fresh scene's; triangles (settled): {churned:?}",
            churn.objects.len()
        );
        assert_eq!(churned, fresh, "round {round}");
        assert!(covered > 500 && differ == 0, "round {round}: {differ} of {covered} pixels differ");
        let shared = app.world().resource::<NlstDiagnostics>().shared_hulls;
        assert_eq!(shared, fresh_shared, "round {round}: shared hulls held, none left over");
    }
    let counts = churn.counts;
    println!("changes (spawn, despawn, reshape, twist, untwist, replace, detail, turn): {counts:?}");
    assert!(counts.iter().all(|&n| n > 5), "{counts:?}");
}

/// Spawns an object of `sdf` twisted about the y axis.
fn spawn_twisted(app: &mut App, sdf: &Handle<Sdf>) -> Entity {
    let shape = app.world_mut().spawn(SdfShape(sdf.clone())).id();
    app.world_mut().spawn((twist(0.5), DeformerOf(shape)));
    shape
}

/// `node` as an asset of `app`.
fn add_shape(app: &mut App, node: SdfNode) -> Handle<Sdf> {
    app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(node).unwrap())
}

/// Each object's triangle count.
fn triangle_counts<const K: usize>(app: &App, objects: [Entity; K]) -> [usize; K] {
    objects.map(|e| app.world().get::<ComputedSdfHull>(e).unwrap().triangle_count())
}

/// The triangles a fresh app gives an object of `node` and one of it
/// twisted ([`spawn_twisted`]).
fn fresh_plain_and_twisted(node: SdfNode) -> [usize; 2] {
    let mut fresh = headless_app();
    let sdf = add_shape(&mut fresh, node);
    let objects = [fresh.world_mut().spawn(SdfShape(sdf.clone())).id(), spawn_twisted(&mut fresh, &sdf)];
    update_until_meshed(&mut fresh);
    fresh.update();
    triangle_counts(&fresh, objects)
}

#[test]
fn a_shape_replaced_while_a_new_objects_first_triangles_are_chosen_is_built_anew() {
    // A twisted object spawned beside one of its shape already drawn: its
    // first triangles are chosen on the pool, from the shape's hulls. The
    // shape replaced before they are done (by one of the same bounds, so
    // the same hull settings), the build is dropped and the object built
    // from the new shape: the hulls a fresh app gives the new shape.
    let cube = SdfNode::cuboid(DVec3::splat(0.5));
    let mut app = headless_app();
    let sdf = add_shape(&mut app, SdfNode::sphere(0.5));
    let plain = app.world_mut().spawn(SdfShape(sdf.clone())).id();
    update_until_meshed(&mut app);
    let shape = spawn_twisted(&mut app, &sdf);
    app.update();
    assert_eq!(app.world().resource::<NlstDiagnostics>().objects_waiting, 1, "its first build under way");
    let _ = app.world_mut().resource_mut::<Assets<Sdf>>().insert(sdf.id(), Sdf::new(cube.clone()).unwrap());
    // Every frame until it is drawn counts it as waiting.
    for frame in 0.. {
        app.update();
        if app.world().get::<ComputedSdfHull>(shape).unwrap().generation() > 0 {
            break;
        }
        assert!(frame < 1000, "never built");
        assert_eq!(app.world().resource::<NlstDiagnostics>().objects_waiting, 1, "frame {frame}");
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    app.update();
    let (now, expected) = (triangle_counts(&app, [plain, shape]), fresh_plain_and_twisted(cube));
    println!("after the replacement: {now:?} triangles, a fresh app's {expected:?}");
    assert_eq!(now, expected);
}

#[test]
fn an_object_given_another_shape_while_its_first_triangles_are_chosen_waits_until_it_is_drawn() {
    // Its build for the old shape is dropped when done, and one for the new
    // shape starts the frame after: in between, the object is still counted
    // as waiting, so that a headless capture does not go ahead without it.
    let mut app = headless_app();
    let (sphere, torus) = (add_shape(&mut app, SdfNode::sphere(0.5)), add_shape(&mut app, SdfNode::torus(0.6, 0.2)));
    for sdf in [&sphere, &torus] {
        app.world_mut().spawn(SdfShape(sdf.clone()));
    }
    update_until_meshed(&mut app);
    let shape = spawn_twisted(&mut app, &sphere);
    app.update();
    assert_eq!(app.world().resource::<NlstDiagnostics>().objects_waiting, 1, "its first build under way");
    app.world_mut().entity_mut(shape).insert(SdfShape(torus.clone()));
    let mut frames = 0;
    while app.world().get::<ComputedSdfHull>(shape).unwrap().generation() == 0 {
        assert!(frames < 1000, "never built");
        assert_eq!(app.world().resource::<NlstDiagnostics>().objects_waiting, 1, "frame {frames}");
        std::thread::sleep(std::time::Duration::from_millis(2));
        app.update();
        frames += 1;
    }
    let hull = app.world().get::<ComputedSdfHull>(shape).unwrap();
    println!("drawn {frames} frames after it took the torus, with {} triangles", hull.triangle_count());
    assert!(hull.triangle_count() > 0);
}

#[test]
fn a_shape_replaced_while_it_is_meshed_is_meshed_anew() {
    // A new shape's hulls are meshed on the pool; the shape replaced before
    // its objects take them (by one of the same bounds, so the same hull
    // settings), that build is dropped and the new shape meshed: both its
    // objects get the hulls a fresh app gives the new shape.
    let cube = SdfNode::cuboid(DVec3::splat(0.5));
    let mut app = headless_app();
    let sdf = add_shape(&mut app, SdfNode::sphere(0.5));
    let objects = [app.world_mut().spawn(SdfShape(sdf.clone())).id(), spawn_twisted(&mut app, &sdf)];
    app.update();
    assert_eq!(app.world().resource::<NlstDiagnostics>().shapes_meshing, 1, "meshed on the pool");
    let _ = app.world_mut().resource_mut::<Assets<Sdf>>().insert(sdf.id(), Sdf::new(cube.clone()).unwrap());
    update_until_meshed(&mut app);
    app.update();
    let (now, expected) = (triangle_counts(&app, objects), fresh_plain_and_twisted(cube));
    println!("after the replacement: {now:?} triangles, a fresh app's {expected:?}");
    assert_eq!(now, expected);
}

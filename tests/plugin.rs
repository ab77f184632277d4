//! The plugin in headless Bevy apps on lavapipe: an SDF object appears, is
//! composited with meshes by depth both ways, and survives its lifecycle.

mod support;

use bevy::core_pipeline::tonemapping::{DebandDither, Tonemapping};
use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use bevy_nlst::prelude::*;
use nlst::glam::DVec3;
use support::app::{capture, headless_app, pixel, save, spawn_camera, update_until_meshed};
use support::prepass_readback;

fn unlit_sdf(color: Color) -> SdfMaterial {
    SdfMaterial { base_color: color, unlit: true, ..default() }
}

#[test]
fn an_sdf_sphere_appears_where_the_cpu_says() {
    let mut app = headless_app();
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(1.0)).unwrap());
    app.world_mut().spawn((SdfShape(sdf), unlit_sdf(Color::srgb(0.0, 1.0, 0.0))));
    let (_, image) =
        spawn_camera(&mut app, 64, 64, Vec3::new(0.0, 0.0, 4.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    let shot = capture(&mut app, &image, 3);
    save(&shot, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_sphere.png"));
    assert_eq!(pixel(&shot, 32, 32)[..3], [0, 255, 0], "the centre shows the sphere");
    assert_eq!(pixel(&shot, 1, 1)[..3], [0, 0, 255], "the corner shows the clear colour");
}

/// The grabbed-sphere scene of the core, spawned in Bevy: shape and deformers.
fn spawn_scene(app: &mut App, scene: &nlst::scene::Scene, material: SdfMaterial) -> Entity {
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(scene.shape.clone()).unwrap());
    let shape = app.world_mut().spawn((SdfShape(sdf), material)).id();
    for (order, layer) in scene.deformations.layers.iter().enumerate() {
        app.world_mut().spawn((SdfDeformer::new(layer.clone(), order as i32), DeformerOf(shape)));
    }
    shape
}

fn load_scene(name: &str) -> nlst::scene::Scene {
    nlst::scene::Scene::load(format!("{}/crates/nlst/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// Where the ray `o + t d` enters the box `center ± half`, if it does.
fn ray_box(o: nlst::glam::DVec3, d: nlst::glam::DVec3, center: nlst::glam::DVec3, half: f64) -> Option<f64> {
    let b =
        nlst::math::Aabb { min: center - nlst::glam::DVec3::splat(half), max: center + nlst::glam::DVec3::splat(half) };
    b.ray_interval(o, d).filter(|(t0, _)| *t0 > 0.0).map(|(t0, _)| t0)
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Seen {
    Background,
    Sdf,
    Cube,
}

fn classify(p: [u8; 4]) -> Option<Seen> {
    match p[..3] {
        [0, 0, 255] => Some(Seen::Background),
        [0, 255, 0] => Some(Seen::Sdf),
        [255, 0, 0] => Some(Seen::Cube),
        _ => None,
    }
}

/// Renders the grabbed sphere cut by a red cube; returns (pixels judged,
/// pixels wrong, pixels where the cube is in front, where the SDF is).
fn composite_errors(debug_view: NlstDebugView) -> (usize, usize, usize, usize) {
    const N: u32 = 96;
    let scene = load_scene("grabbed_sphere");
    let cam = scene.camera.clone();
    let mut app = headless_app();
    app.world_mut().resource_mut::<NlstSettings>().debug_view = debug_view;
    spawn_scene(&mut app, &scene, unlit_sdf(Color::srgb(0.0, 1.0, 0.0)));
    let (center, half) = (nlst::glam::DVec3::new(0.6, 0.2, 0.2), 0.55);
    let cube = app.world_mut().resource_mut::<Assets<Mesh>>().add(Cuboid::from_length(2.0 * half as f32));
    let red = app.world_mut().resource_mut::<Assets<StandardMaterial>>().add(StandardMaterial {
        base_color: Color::srgb(1.0, 0.0, 0.0),
        unlit: true,
        ..default()
    });
    app.world_mut().spawn((Mesh3d(cube), MeshMaterial3d(red), Transform::from_translation(center.as_vec3())));
    let (_, image) =
        spawn_camera(&mut app, N, N, cam.eye.as_vec3(), cam.target.as_vec3(), TextureFormat::Rgba8UnormSrgb);
    let shot = capture(&mut app, &image, 3);
    save(&shot, &format!("{}/plugin_composite_{debug_view:?}.png", env!("CARGO_TARGET_TMPDIR")));
    // The expected image: CPU NLST for the SDF, the analytic box for the cube.
    let prepared = scene.prepare().unwrap();
    let cpu = prepared.render(nlst::trace::Method::Nlst, N);
    let expected: Vec<(Seen, f64)> = (0..N * N)
        .map(|i| {
            let (x, y) = (i % N, i / N);
            let ray = cam.ray(x, y, N, N);
            let sdf = (cpu.pixels[i as usize].outcome == nlst::trace::Outcome::Hit).then_some(cpu.pixels[i as usize].t);
            match (sdf, ray_box(ray.origin, ray.dir, center, half)) {
                (None, None) => (Seen::Background, f64::INFINITY),
                (Some(_), None) => (Seen::Sdf, f64::INFINITY),
                (None, Some(_)) => (Seen::Cube, f64::INFINITY),
                (Some(s), Some(c)) => (if s < c { Seen::Sdf } else { Seen::Cube }, (s - c).abs()),
            }
        })
        .collect();
    let (mut judged, mut wrong, mut cube_front, mut sdf_front) = (0, 0, 0, 0);
    for y in 1..N - 1 {
        for x in 1..N - 1 {
            let (want, gap) = expected[(y * N + x) as usize];
            // Judge only pixels whose neighbours agree and whose surfaces are apart.
            let uniform = (-1i32..=1).all(|dy| {
                (-1i32..=1).all(|dx| expected[((y as i32 + dy) as u32 * N + (x as i32 + dx) as u32) as usize].0 == want)
            });
            if !uniform || gap < 0.02 {
                continue;
            }
            judged += 1;
            if gap.is_finite() {
                if want == Seen::Cube { cube_front += 1 } else { sdf_front += 1 }
            }
            if classify(pixel(&shot, x, y)) != Some(want) {
                wrong += 1;
            }
        }
    }
    (judged, wrong, cube_front, sdf_front)
}

#[test]
fn meshes_and_sdf_objects_occlude_each_other_by_depth() {
    let (judged, wrong, cube_front, sdf_front) = composite_errors(NlstDebugView::None);
    println!("composite: {wrong} of {judged} pixels wrong; cube in front on {cube_front}, SDF in front on {sdf_front}");
    assert!(cube_front > 100 && sdf_front > 100, "both orders must occur ({cube_front}, {sdf_front})");
    assert!(composite_is_right(judged, wrong), "{wrong} of {judged} pixels show the farther surface");
}

/// At most 0.5% of the judged pixels may show the wrong surface.
fn composite_is_right(judged: usize, wrong: usize) -> bool {
    wrong * 200 <= judged
}

#[test]
fn without_the_depth_test_the_composite_check_fails() {
    // The negative control: drawing the SDF on top must be caught by the same check.
    let (judged, wrong, cube_front, _) = composite_errors(NlstDebugView::OnTop);
    assert!(
        wrong * 2 >= cube_front && !composite_is_right(judged, wrong),
        "{wrong} of {judged} wrong, but the cube is in front on {cube_front}"
    );
}

fn green_pixels(image: &Image) -> usize {
    (0..image.height())
        .flat_map(|y| (0..image.width()).map(move |x| (x, y)))
        .filter(|&(x, y)| pixel(image, x, y)[..3] == [0, 255, 0])
        .count()
}

#[test]
fn spawn_deform_swap_resize_and_despawn() {
    let mut app = headless_app();
    let sphere = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.6)).unwrap());
    let shape = app.world_mut().spawn((SdfShape(sphere), unlit_sdf(Color::srgb(0.0, 1.0, 0.0)))).id();
    let (camera, image) =
        spawn_camera(&mut app, 64, 64, Vec3::new(0.0, 0.0, 4.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    let first = green_pixels(&capture(&mut app, &image, 2));
    assert!(first > 200, "the sphere covers {first} pixels");

    // A grab that pulls the top up: more of the object on screen.
    let grab = Deformer::Kelvinlet(Kelvinlet::grab(DVec3::new(0.0, 0.6, 0.0), 0.4, DVec3::new(0.0, 0.6, 0.0)));
    let deformer = app.world_mut().spawn((SdfDeformer::new(grab, 0), DeformerOf(shape))).id();
    let grabbed = capture(&mut app, &image, 1);
    let pulled = green_pixels(&grabbed);
    assert!(pulled > first + 20, "the grab must show: {pulled} vs {first} pixels");
    assert_eq!(pixel(&grabbed, 32, 14)[..3], [0, 255, 0], "the pulled tip");
    // Changing the deformer's parameters updates the image.
    if let Some(mut d) = app.world_mut().get_mut::<SdfDeformer>(deformer) {
        d.deformer = Deformer::Kelvinlet(Kelvinlet::grab(DVec3::new(0.0, 0.6, 0.0), 0.4, DVec3::new(0.6, 0.0, 0.0)));
    }
    let sideways = capture(&mut app, &image, 1);
    assert_ne!(pixel(&sideways, 32, 14)[..3], [0, 255, 0], "the tip moved away");
    app.world_mut().entity_mut(deformer).despawn();

    // Another asset: a small box.
    let small =
        app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::cuboid(DVec3::splat(0.2))).unwrap());
    app.world_mut().entity_mut(shape).insert(SdfShape(small));
    let swapped = green_pixels(&capture(&mut app, &image, 1));
    assert!(swapped > 10 && swapped * 3 < first, "the box covers {swapped} pixels");

    // A new target size, then a 1×1 target.
    for (w, h) in [(40, 24), (1, 1)] {
        let resized = app.world_mut().resource_mut::<Assets<Image>>().add(Image::new_target_texture(
            w,
            h,
            TextureFormat::Rgba8UnormSrgb,
            None,
        ));
        app.world_mut().entity_mut(camera).insert(bevy::camera::RenderTarget::Image(resized.clone().into()));
        let shot = capture(&mut app, &resized, 1);
        assert_eq!((shot.width(), shot.height()), (w, h));
        assert_eq!(pixel(&shot, w / 2, h / 2)[..3], [0, 255, 0], "{w}x{h}: the object is in the middle");
    }

    // Despawned: gone from the image.
    app.world_mut().entity_mut(shape).despawn();
    app.world_mut().entity_mut(camera).insert(bevy::camera::RenderTarget::Image(image.clone().into()));
    assert_eq!(green_pixels(&capture(&mut app, &image, 1)), 0);
}

#[test]
fn several_cameras_each_see_the_object() {
    let mut app = headless_app();
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::torus(0.8, 0.3)).unwrap());
    app.world_mut().spawn((SdfShape(sdf), unlit_sdf(Color::srgb(0.0, 1.0, 0.0))));
    let (_, front) =
        spawn_camera(&mut app, 48, 48, Vec3::new(0.0, 0.0, 4.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    let (_, top) = spawn_camera(&mut app, 48, 48, Vec3::new(0.0, 4.0, 0.01), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    let (a, b) = (capture(&mut app, &front, 2), capture(&mut app, &top, 0));
    // Edge-on, the torus is a band; from above, a ring with a hole.
    assert!(green_pixels(&a) > 50 && green_pixels(&b) > 200, "{} / {}", green_pixels(&a), green_pixels(&b));
    assert_eq!(pixel(&a, 24, 24)[..3], [0, 255, 0]);
    assert_eq!(pixel(&b, 24, 24)[..3], [0, 0, 255], "the hole");
}

fn f16_is_finite(bits: u16) -> bool {
    bits & 0x7c00 != 0x7c00
}

#[test]
fn hdr_lit_frames_with_fold_overs_have_no_nan_or_inf() {
    let mut app = headless_app();
    app.world_mut().resource_mut::<NlstSettings>().debug_view = NlstDebugView::Flags;
    let scene = load_scene("foldover");
    spawn_scene(&mut app, &scene, SdfMaterial::default());
    app.world_mut()
        .spawn((DirectionalLight::default(), Transform::from_xyz(1.0, 2.0, 3.0).looking_at(Vec3::ZERO, Vec3::Y)));
    app.world_mut().spawn((PointLight { intensity: 1e6, ..default() }, Transform::from_xyz(-1.0, 1.0, 2.0)));
    let cam = scene.camera.clone();
    let (camera, image) =
        spawn_camera(&mut app, 64, 64, cam.eye.as_vec3(), cam.target.as_vec3(), TextureFormat::Rgba16Float);
    app.world_mut().entity_mut(camera).insert(bevy::camera::Hdr);
    let shot = capture(&mut app, &image, 2);
    let data = shot.data.as_ref().unwrap();
    let values: Vec<u16> = data.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect();
    assert_eq!(values.len(), 64 * 64 * 4);
    assert!(values.iter().all(|&v| f16_is_finite(v)), "NaN or Inf in the HDR frame");
    // Fold-over pixels are flagged red in this view; lit pixels are not black.
    let red = values.chunks_exact(4).filter(|p| p[0] > 0x3800 && p[1] < 0x3000 && p[2] < 0x3000).count();
    let lit = values.chunks_exact(4).filter(|p| p[1] > 0x2000).count();
    assert!(red > 20 && lit > 200, "{red} flagged, {lit} lit pixels");
}

#[test]
fn msaa_views_render_the_object() {
    let mut app = headless_app();
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(1.0)).unwrap());
    app.world_mut().spawn((SdfShape(sdf), unlit_sdf(Color::srgb(0.0, 1.0, 0.0))));
    let (camera, image) =
        spawn_camera(&mut app, 48, 48, Vec3::new(0.0, 0.0, 4.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    app.world_mut().entity_mut(camera).insert(Msaa::Sample4);
    let shot = capture(&mut app, &image, 2);
    // Every sample of a pixel gets the pixel's traced colour: the centre is exact.
    assert_eq!(pixel(&shot, 24, 24)[..3], [0, 255, 0]);
    assert_eq!(pixel(&shot, 1, 1)[..3], [0, 0, 255]);
}

#[test]
fn a_changed_asset_rebuilds_the_hull_and_the_image() {
    // What hot reloading does: the asset changes in place and the object follows.
    let mut app = headless_app();
    let handle = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.3)).unwrap());
    let shape = app.world_mut().spawn((SdfShape(handle.clone()), unlit_sdf(Color::srgb(0.0, 1.0, 0.0)))).id();
    let (_, image) =
        spawn_camera(&mut app, 48, 48, Vec3::new(0.0, 0.0, 4.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    let before = green_pixels(&capture(&mut app, &image, 2));
    let generation = app.world().get::<ComputedSdfHull>(shape).unwrap().generation();
    let _ = app.world_mut().resource_mut::<Assets<Sdf>>().insert(handle.id(), Sdf::new(SdfNode::sphere(0.9)).unwrap());
    let after = green_pixels(&capture(&mut app, &image, 1));
    assert!(app.world().get::<ComputedSdfHull>(shape).unwrap().generation() > generation);
    assert!(after > 4 * before, "{before} → {after} pixels");
}

#[test]
fn a_new_shape_is_meshed_off_the_main_thread_and_a_changed_one_in_its_frame() {
    let mut app = headless_app();
    let add = |app: &mut App, radius: f64| {
        app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(radius)).unwrap())
    };
    let diagnostics = |app: &App| app.world().resource::<NlstDiagnostics>().clone();
    let generation = |app: &App, e: Entity| app.world().get::<ComputedSdfHull>(e).unwrap().generation();
    let sdf = add(&mut app, 0.3);
    let first = app.world_mut().spawn(SdfShape(sdf.clone())).id();
    // Its first frame meshes nothing on the main thread: the object waits.
    app.update();
    let d = diagnostics(&app);
    assert_eq!((d.shapes_meshing, d.objects_waiting, d.hulls_rebuilt, d.rest_hulls_built), (1, 1, 0, 0));
    assert_eq!(generation(&app, first), 0, "not built before its shape is meshed");
    assert_eq!(update_until_meshed(&mut app), (1, 1), "built once its shape is meshed, which happens once");
    assert_eq!(generation(&app, first), 1);
    // Another object of the shape takes its hulls in its first frame.
    let second = app.world_mut().spawn(SdfShape(sdf.clone())).id();
    app.update();
    let d = diagnostics(&app);
    assert_eq!((generation(&app, second), d.objects_waiting, d.rest_hulls_built), (1, 0, 0));
    // A shape drawn that changes (a sculpt, a reload) is meshed again in the
    // frame that sees the change: its objects never wait.
    let triangles = app.world().get::<ComputedSdfHull>(first).unwrap().triangle_count();
    let _ = app.world_mut().resource_mut::<Assets<Sdf>>().insert(sdf.id(), Sdf::new(SdfNode::sphere(0.9)).unwrap());
    for frame in 0..3 {
        app.update();
        assert_eq!(diagnostics(&app).objects_waiting, 0, "a changed shape is meshed in its frame");
        // Rebuilt in the frame of the change (the hull update runs after
        // Bevy sends the frame's asset events), and once.
        assert!([first, second].iter().all(|&e| generation(&app, e) == 2), "frame {frame}: both rebuilt once");
    }
    let grown = app.world().get::<ComputedSdfHull>(first).unwrap().triangle_count();
    assert_ne!(grown, triangles, "the new shape's hull");
    // Off: a new shape's objects are built in their first frame.
    app.world_mut().resource_mut::<NlstSettings>().build_hulls_in_background = false;
    let sdf = add(&mut app, 0.5);
    let third = app.world_mut().spawn(SdfShape(sdf)).id();
    app.update();
    let d = diagnostics(&app);
    assert_eq!((generation(&app, third), d.shapes_meshing, d.objects_waiting, d.rest_hulls_built), (1, 0, 0, 1));
}

#[test]
fn sdf_files_load_and_bad_ones_fail_with_the_field_named() {
    let mut app = headless_app();
    let server = app.world().resource::<AssetServer>().clone();
    let good: Handle<Sdf> = server.load("shapes/blob.sdf.ron");
    let bad: Handle<Sdf> = server.load("tests/negative_radius.sdf.ron");
    for _ in 0..100 {
        app.update();
        if server.is_loaded(&good) && server.load_state(&bad).is_failed() {
            break;
        }
    }
    assert!(app.world().resource::<Assets<Sdf>>().get(&good).is_some_and(|s| s.program().code().len() > 3));
    let bevy::asset::LoadState::Failed(error) = server.load_state(&bad) else {
        panic!("the bad file must fail to load")
    };
    let message = error.to_string();
    assert!(message.contains("Sphere.radius"), "{message}");
}

#[test]
fn lit_sdf_looks_like_a_lit_standard_material_mesh() {
    for ambient in [0.0, 500.0] {
        let shot = lit_scene(ambient, Look::PLAIN);
        let (mean, worst, count) = mirror_difference(&shot, &shot);
        println!(
            "ambient {ambient}: lit SDF vs StandardMaterial mesh: {count} pixel pairs, mean |Δ| {mean:.2}/255, worst {worst:.0}/255"
        );
        assert!(count > 800, "both spheres must be on screen ({count} pairs)");
        assert!(mean < 6.0, "the SDF is lit unlike StandardMaterial: mean difference {mean:.2}/255");
    }
}

/// How a camera turns light into pixels.
#[derive(Clone, Copy, Debug)]
struct Look {
    tonemapping: Tonemapping,
    hdr: bool,
    dither: DebandDither,
}

impl Look {
    const PLAIN: Look = Look { tonemapping: Tonemapping::None, hdr: false, dither: DebandDither::Disabled };
}

/// A mesh sphere and an SDF sphere, mirror images under x → −x, in light
/// without an x component: the same shading model gives mirrored pixels alike.
fn lit_scene(ambient: f32, look: Look) -> Image {
    lit_scene_with(ambient, look, None)
}

/// As [`lit_scene`], the camera's projection jittered by `jitter` pixels (TAA's `TemporalJitter`).
fn lit_scene_with(ambient: f32, look: Look, jitter: Option<Vec2>) -> Image {
    lit_scene_configured(ambient, look, jitter, "", &|_| {})
}

/// As [`lit_scene_with`], the camera given more components by `configure`
/// (the shot named with `label`).
fn lit_scene_configured(ambient: f32, look: Look, jitter: Option<Vec2>, label: &str, configure: &CameraSetup) -> Image {
    const N: u32 = 96;
    let mut app = headless_app();
    app.world_mut().insert_resource(GlobalAmbientLight { brightness: ambient, ..default() });
    let base = Color::srgb(0.6, 0.5, 0.4);
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.8)).unwrap());
    app.world_mut().spawn((
        SdfShape(sdf),
        SdfMaterial { base_color: base, perceptual_roughness: 0.5, ..default() },
        Transform::from_xyz(1.0, 0.0, 0.0),
    ));
    let mesh = app.world_mut().resource_mut::<Assets<Mesh>>().add(Sphere::new(0.8).mesh().uv(128, 64));
    let material = app.world_mut().resource_mut::<Assets<StandardMaterial>>().add(StandardMaterial {
        base_color: base,
        perceptual_roughness: 0.5,
        ..default()
    });
    app.world_mut().spawn((Mesh3d(mesh), MeshMaterial3d(material), Transform::from_xyz(-1.0, 0.0, 0.0)));
    app.world_mut().spawn((
        DirectionalLight { illuminance: 5_000.0, ..default() },
        Transform::from_xyz(0.0, 2.0, 3.0).looking_at(Vec3::ZERO, Vec3::Y),
    ));
    let (camera, image) =
        spawn_camera(&mut app, N, N, Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    app.world_mut().entity_mut(camera).insert((look.tonemapping, look.dither));
    if look.hdr {
        app.world_mut().entity_mut(camera).insert(bevy::camera::Hdr);
    }
    if let Some(offset) = jitter {
        app.world_mut().entity_mut(camera).insert(bevy::render::camera::TemporalJitter { offset });
    }
    configure(&mut app.world_mut().entity_mut(camera));
    // Enough frames for a temporal filter to settle.
    let shot = capture(&mut app, &image, if label.is_empty() { 3 } else { 24 });
    let name = format!(
        "plugin_lit_{ambient}_{:?}_{}{}",
        look.tonemapping,
        if look.hdr { "hdr" } else { "ldr" },
        if jitter.is_some() { "_jittered" } else { "" }
    ) + label;
    save(&shot, &format!("{}/{name}.png", env!("CARGO_TARGET_TMPDIR")));
    shot
}

/// Mean and worst |Δ| (of 255, over RGB) between the SDF sphere's pixels in
/// `sdf_shot` (right half) and their mirror images on the mesh sphere in
/// `mesh_shot`, and how many pairs were compared.
fn mirror_difference(sdf_shot: &Image, mesh_shot: &Image) -> (f64, f64, usize) {
    let n = sdf_shot.width();
    // The clear colour as the view wrote it (tonemapped and dithered in HDR views).
    let background = |shot: &Image, p: [u8; 4]| {
        let corner = pixel(shot, 0, 0);
        (0..3).all(|c| p[c].abs_diff(corner[c]) <= 4)
    };
    let (mut total, mut count, mut worst) = (0.0, 0, 0.0f64);
    for y in 0..n {
        for x in n / 2..n {
            let (sdf_px, mesh_px) = (pixel(sdf_shot, x, y), pixel(mesh_shot, n - 1 - x, y));
            if background(sdf_shot, sdf_px) || background(mesh_shot, mesh_px) {
                continue;
            }
            let d = (0..3).map(|c| (sdf_px[c] as f64 - mesh_px[c] as f64).abs()).sum::<f64>() / 3.0;
            total += d;
            worst = worst.max(d);
            count += 1;
        }
    }
    (total / count.max(1) as f64, worst, count)
}

#[test]
fn ldr_and_hdr_views_tonemap_sdf_objects_like_meshes() {
    // Bevy's default (TonyMcMapface) and the other LUT methods (the tests
    // build with `tonemapping_luts`), and methods without a LUT, each in an
    // LDR view (the composite tonemaps, debanded as Bevy's default camera is)
    // and an HDR one (Bevy's tonemapping pass does).
    let methods = [
        Tonemapping::TonyMcMapface,
        Tonemapping::AgX,
        Tonemapping::BlenderFilmic,
        Tonemapping::AcesFitted,
        Tonemapping::KhronosPbrNeutral,
        Tonemapping::Reinhard,
    ];
    let mut plain_ldr = None;
    for tonemapping in methods {
        for hdr in [false, true] {
            let look = Look { tonemapping, hdr, dither: DebandDither::Enabled };
            let shot = lit_scene(500.0, look);
            let (mean, worst, count) = mirror_difference(&shot, &shot);
            println!(
                "{tonemapping:?} {}: SDF vs StandardMaterial mesh: {count} pixel pairs, mean |Δ| {mean:.2}/255, worst {worst:.0}/255",
                if hdr { "HDR" } else { "LDR" }
            );
            assert!(count > 800, "both spheres must be on screen ({count} pairs)");
            assert!(mean <= 2.0, "{look:?}: the SDF is tonemapped unlike the mesh: mean |Δ| {mean:.2}/255");
            if tonemapping == Tonemapping::AcesFitted && !hdr {
                plain_ldr = Some(shot);
            }
        }
    }
    // The control: the SDF without tonemapping against the tonemapped mesh
    // (what the composite drew before) is far off, so the check can fail.
    let untonemapped = lit_scene(500.0, Look::PLAIN);
    let (mean, _, _) = mirror_difference(&untonemapped, plain_ldr.as_ref().unwrap());
    println!("control: SDF without tonemapping vs the AcesFitted mesh: mean |Δ| {mean:.2}/255");
    assert!(mean > 8.0, "tonemapping must change the image for the check to mean anything ({mean:.2}/255)");
}

#[test]
fn the_hull_detail_setting_refines_every_hull() {
    let mut app = headless_app();
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::torus(0.8, 0.3)).unwrap());
    // One twisted (drawn through the meshed hull), one without layers (its
    // hull decimated to within a fraction of a cell).
    let twisted = app.world_mut().spawn(SdfShape(sdf.clone())).id();
    let twist = TwistWarp { origin: DVec3::ZERO, axis: DVec3::Y, rate: 0.3 };
    app.world_mut().spawn((SdfDeformer::new(Deformer::Twist(twist), 0), DeformerOf(twisted)));
    let plain = app.world_mut().spawn(SdfShape(sdf)).id();
    update_until_meshed(&mut app);
    let triangles =
        |app: &App| [twisted, plain].map(|e| app.world().get::<ComputedSdfHull>(e).unwrap().triangle_count());
    let coarse = triangles(&app);
    app.world_mut().resource_mut::<NlstSettings>().hull_detail = 2.0;
    // Hulls at another detail are meshed off the main thread, the objects
    // drawn with their coarse ones meanwhile.
    app.update();
    assert_eq!(triangles(&app), coarse, "drawn as they were until the finer hulls are meshed");
    update_until_meshed(&mut app);
    let fine = triangles(&app);
    println!("twisted: {} → {} triangles; without layers: {} → {}", coarse[0], fine[0], coarse[1], fine[1]);
    // Half the cell: four times the surface-nets triangles.
    assert!(coarse[0] > 100 && fine[0] > 3 * coarse[0], "twisted: {} → {} triangles", coarse[0], fine[0]);
    // Half the decimation's error: on a curved surface a chord's sag grows
    // with its length squared, so about twice the triangles.
    assert!(coarse[1] > 100 && 2 * fine[1] > 3 * coarse[1], "without layers: {} → {} triangles", coarse[1], fine[1]);
    assert!(coarse[1] * 4 < coarse[0], "without layers, the hull is decimated: {} against {}", coarse[1], coarse[0]);
    // Nothing changed: no rebuild.
    let generation = app.world().get::<ComputedSdfHull>(plain).unwrap().generation();
    app.update();
    assert_eq!(app.world().get::<ComputedSdfHull>(plain).unwrap().generation(), generation);
}

#[test]
fn several_sdf_objects_each_with_their_own_stack_occlude_each_other() {
    let mut app = headless_app();
    let sphere = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.6)).unwrap());
    // Green in front (z = 1), red behind (z = −1) and to the right; the red one is twisted apart.
    let green = app
        .world_mut()
        .spawn((SdfShape(sphere.clone()), unlit_sdf(Color::srgb(0.0, 1.0, 0.0)), Transform::from_xyz(0.0, 0.0, 1.0)))
        .id();
    let red = app
        .world_mut()
        .spawn((SdfShape(sphere), unlit_sdf(Color::srgb(1.0, 0.0, 0.0)), Transform::from_xyz(0.7, 0.0, -1.0)))
        .id();
    let grab = Kelvinlet::grab(DVec3::new(0.0, 0.6, 0.0), 0.4, DVec3::new(0.0, 0.5, 0.0));
    app.world_mut().spawn((SdfDeformer::new(Deformer::Kelvinlet(grab), 0), DeformerOf(red)));
    let (_, image) =
        spawn_camera(&mut app, 64, 64, Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    let shot = capture(&mut app, &image, 2);
    save(&shot, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_two_objects.png"));
    let count = |c: [u8; 3]| {
        (0..64).flat_map(|y| (0..64).map(move |x| (x, y))).filter(|&(x, y)| pixel(&shot, x, y)[..3] == c).count()
    };
    let (g, r) = (count([0, 255, 0]), count([255, 0, 0]));
    assert!(g > 150 && r > 50, "green {g}, red {r} pixels");
    // Where both project, the nearer (green) one shows.
    assert_eq!(pixel(&shot, 34, 32)[..3], [0, 255, 0]);
    assert_ne!(app.world().get::<ComputedSdfHull>(green).unwrap().triangle_count(), 0);
    assert!(app.world().get::<ComputedSdfHull>(red).unwrap().generation() > 0);
}

/// The scene of `several_sdf_objects…` (a rigid sphere before a grabbed one)
/// with programs specialised or not; the image once every trace runs what the
/// setting asks for, and how many traces ran a specialised tracer.
fn two_objects_frame(specialise: bool) -> (Image, usize) {
    two_objects_frame_with(
        NlstSettings { specialise_programs: specialise, ..default() },
        if specialise { 2 } else { 0 },
    )
}

/// [`two_objects_frame`] with `settings`, waiting until `expected` traces run
/// a specialised tracer.
fn two_objects_frame_with(settings: NlstSettings, expected: usize) -> (Image, usize) {
    let (image, diagnostics) = two_objects_diagnostics(settings, expected);
    (image, diagnostics.specialised_traces)
}

/// [`two_objects_frame_with`], returning the frame's diagnostics.
fn two_objects_diagnostics(settings: NlstSettings, expected: usize) -> (Image, NlstDiagnostics) {
    let mut app = headless_app();
    app.insert_resource(settings);
    let sphere = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.6)).unwrap());
    let capsule = SdfNode::capsule(DVec3::new(0.0, -0.4, 0.0), DVec3::new(0.0, 0.4, 0.0), 0.35);
    let capsule = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(capsule).unwrap());
    app.world_mut().spawn((
        SdfShape(sphere),
        unlit_sdf(Color::srgb(0.0, 1.0, 0.0)),
        Transform::from_xyz(0.0, 0.0, 1.0),
    ));
    let red = app
        .world_mut()
        .spawn((SdfShape(capsule), unlit_sdf(Color::srgb(1.0, 0.0, 0.0)), Transform::from_xyz(0.7, 0.0, -1.0)))
        .id();
    let grab = Kelvinlet::grab(DVec3::new(0.0, 0.6, 0.0), 0.4, DVec3::new(0.0, 0.5, 0.0));
    app.world_mut().spawn((SdfDeformer::new(Deformer::Kelvinlet(grab), 0), DeformerOf(red)));
    let (_, image) =
        spawn_camera(&mut app, 64, 64, Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    // Until both objects run their specialised tracers (they compile while
    // the interpreter draws).
    capture_once(&mut app, &image, |d| d.specialised_traces == expected)
}

/// Updates `app` until its diagnostics are `ready` (at most 600 frames), then
/// captures `image`: the frame and its diagnostics.
fn capture_once(
    app: &mut App,
    image: &Handle<Image>,
    ready: impl Fn(&NlstDiagnostics) -> bool,
) -> (Image, NlstDiagnostics) {
    for _ in 0..600 {
        app.update();
        if ready(app.world().resource::<NlstDiagnostics>()) {
            break;
        }
    }
    let shot = capture(app, image, 1);
    (shot, app.world().resource::<NlstDiagnostics>().clone())
}

#[test]
fn rasterised_start_points_draw_what_the_hull_walk_draws() {
    // The grabbed capsule's first segments from its hull rasterised from the
    // camera, or from the BVH walk: the same image (the rigid sphere needs
    // no start points either way). At the default threshold the capsule is
    // too small in this 64×64 view to be worth a raster.
    let always = NlstSettings { rasterise_starts_min_pixels: 0, ..default() };
    let (walked, off) = two_objects_diagnostics(NlstSettings { rasterise_starts: false, ..always.clone() }, 2);
    let (rasterised, on) = two_objects_diagnostics(always, 2);
    let (_, small) = two_objects_diagnostics(NlstSettings::default(), 2);
    save(&rasterised, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_rasterised_starts.png"));
    assert_eq!((off.traces, off.rasterised_traces), (2, 0), "the setting off: no raster");
    assert_eq!((on.traces, on.rasterised_traces), (2, 1), "the deformed object's starts are rasterised");
    assert_eq!((small.traces, small.rasterised_traces), (2, 0), "below the threshold the capsule walks");
    let red = (0..64)
        .flat_map(|y| (0..64).map(move |x| (x, y)))
        .filter(|&(x, y)| pixel(&rasterised, x, y)[..3] == [255, 0, 0])
        .count();
    assert!(red > 50, "the deformed capsule is drawn ({red} pixels)");
    let differ = (0..64)
        .flat_map(|y| (0..64).map(move |x| (x, y)))
        .filter(|&(x, y)| pixel(&walked, x, y) != pixel(&rasterised, x, y))
        .count();
    assert_eq!(differ, 0, "{differ} of 4096 pixels differ between rasterised and walked start points");
}

#[test]
fn a_views_bind_groups_are_kept_while_what_they_bind_stays() {
    // A rigid sphere and a grabbed capsule whose starts are rasterised, a
    // light casting shadows and a camera with motion vectors: every kind of
    // view bind group. Once all is compiled, frames that move both objects
    // make none; a resized view makes its own anew, and then none again.
    use bevy::core_pipeline::prepass::{DepthPrepass, MotionVectorPrepass};
    let mut app = headless_app();
    app.insert_resource(NlstSettings { rasterise_starts_min_pixels: 0, ..default() });
    let sphere = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.6)).unwrap());
    let capsule = SdfNode::capsule(DVec3::new(0.0, -0.4, 0.0), DVec3::new(0.0, 0.4, 0.0), 0.35);
    let capsule = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(capsule).unwrap());
    let green = app
        .world_mut()
        .spawn((SdfShape(sphere), unlit_sdf(Color::srgb(0.0, 1.0, 0.0)), Transform::from_xyz(-0.8, 0.0, 0.0)))
        .id();
    let red = app
        .world_mut()
        .spawn((SdfShape(capsule), unlit_sdf(Color::srgb(1.0, 0.0, 0.0)), Transform::from_xyz(0.8, 0.0, 0.0)))
        .id();
    let grab = Kelvinlet::grab(DVec3::new(0.0, 0.6, 0.0), 0.4, DVec3::new(0.0, 0.3, 0.0));
    app.world_mut().spawn((SdfDeformer::new(Deformer::Kelvinlet(grab), 0), DeformerOf(red)));
    app.world_mut().spawn((
        DirectionalLight { shadow_maps_enabled: true, ..default() },
        Transform::from_xyz(1.0, 4.0, 2.0).looking_at(Vec3::ZERO, Vec3::Y),
    ));
    let (camera, image) =
        spawn_camera(&mut app, 64, 64, Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    app.world_mut().entity_mut(camera).insert((DepthPrepass, MotionVectorPrepass));
    let diagnostics = |app: &App| app.world().resource::<NlstDiagnostics>().clone();
    // Until both run their specialised tracers and the capsule's starts are
    // rasterised (each compiles while the frames go on).
    let mut most_compiling = 0;
    for _ in 0..600 {
        app.update();
        let d = diagnostics(&app);
        most_compiling = most_compiling.max(d.pipelines_compiling);
        if d.specialised_traces == 2 && d.rasterised_traces == 1 && d.shadow_traces > 0 {
            break;
        }
    }
    // The tracers compiled while the frames went on (seconds each on
    // lavapipe), and the diagnostics counted them until none was left.
    assert!(most_compiling > 0, "no pipeline counted as compiling while the tracers compiled");
    for _ in 0..600 {
        if diagnostics(&app).pipelines_compiling == 0 {
            break;
        }
        app.update();
    }
    assert_eq!(diagnostics(&app).pipelines_compiling, 0, "pipelines still compiling after 600 frames");
    for _ in 0..3 {
        app.update();
    }
    let made = |app: &mut App, frames: usize, shift: f32| {
        (0..frames)
            .map(|i| {
                let x = shift * i as f32 / frames as f32;
                for (entity, at) in [(green, -0.8), (red, 0.8)] {
                    app.world_mut().entity_mut(entity).insert(Transform::from_xyz(at + x, 0.0, 0.0));
                }
                app.update();
                diagnostics(app).bind_groups_made
            })
            .collect::<Vec<_>>()
    };
    let moving = made(&mut app, 10, 0.3);
    let d = diagnostics(&app);
    assert_eq!((d.traces, d.rasterised_traces), (2, 1), "both traced, the capsule rasterised");
    assert!(d.shadow_traces > 0, "the light's views trace the objects");
    assert!(moving.iter().all(|&m| m == 0), "bind groups made while the objects moved: {moving:?}");
    let shot = capture(&mut app, &image, 1);
    save(&shot, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_kept_bind_groups_moved.png"));
    // Moved 0.27 to the right: the sphere's centre at x = -0.53, about
    // pixel 24, the capsule's at 1.07, about pixel 48.
    assert_eq!(pixel(&shot, 24, 32)[..3], [0, 255, 0], "the moved sphere");
    assert_eq!(pixel(&shot, 48, 32)[..3], [255, 0, 0], "the moved capsule");

    let resized = app.world_mut().resource_mut::<Assets<Image>>().add(Image::new_target_texture(
        48,
        40,
        TextureFormat::Rgba8UnormSrgb,
        None,
    ));
    app.world_mut().entity_mut(camera).insert(bevy::camera::RenderTarget::Image(resized.clone().into()));
    let after_resize = made(&mut app, 4, 0.3);
    let steady = made(&mut app, 6, 0.3);
    assert!(after_resize.iter().sum::<usize>() > 0, "the resized view's bind groups are made anew: {after_resize:?}");
    assert!(steady.iter().all(|&m| m == 0), "and then kept: {steady:?}");
    let shot = capture(&mut app, &resized, 1);
    save(&shot, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_kept_bind_groups.png"));
    assert_eq!((shot.width(), shot.height()), (48, 40));
    let count = |c: [u8; 3]| {
        (0..40).flat_map(|y| (0..48).map(move |x| (x, y))).filter(|&(x, y)| pixel(&shot, x, y)[..3] == c).count()
    };
    let (g, r) = (count([0, 255, 0]), count([255, 0, 0]));
    assert!(g > 80 && r > 40, "both drawn in the resized view: green {g}, red {r} pixels");
}

#[test]
fn specialised_tracers_take_over_and_draw_what_the_interpreter_draws() {
    let (interpreted, none) = two_objects_frame(false);
    let (specialised, both) = two_objects_frame(true);
    save(&specialised, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_specialised.png"));
    assert_eq!(none, 0, "with the setting off only the interpreter runs");
    assert_eq!(both, 2, "each object runs its own specialised tracer");
    let colours = |image: &Image, c: [u8; 3]| {
        (0..64).flat_map(|y| (0..64).map(move |x| (x, y))).filter(|&(x, y)| pixel(image, x, y)[..3] == c).count()
    };
    let (g, r) = (colours(&specialised, [0, 255, 0]), colours(&specialised, [255, 0, 0]));
    assert!(g > 150 && r > 50, "green {g}, red {r} pixels");
    let differ = (0..64)
        .flat_map(|y| (0..64).map(move |x| (x, y)))
        .filter(|&(x, y)| pixel(&interpreted, x, y) != pixel(&specialised, x, y))
        .count();
    assert!(differ <= 8, "{differ} of 4096 pixels differ between the interpreter and the specialised tracers");
}

#[test]
fn render_layers_decide_which_camera_traces_an_object() {
    use bevy::camera::visibility::RenderLayers;
    let mut app = headless_app();
    let sphere = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.8)).unwrap());
    app.world_mut().spawn((SdfShape(sphere), unlit_sdf(Color::srgb(0.0, 1.0, 0.0)), RenderLayers::layer(1)));
    let (camera, image) =
        spawn_camera(&mut app, 64, 64, Vec3::new(0.0, 0.0, 4.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    // The camera is on layer 0 only.
    let hidden = green_pixels(&capture(&mut app, &image, 2));
    assert_eq!(hidden, 0, "an object on layer 1 must not show in a layer-0 camera");
    assert_eq!(app.world().resource::<NlstDiagnostics>().traces, 0, "nor be traced");
    app.world_mut().entity_mut(camera).insert(RenderLayers::from_layers(&[0, 1]));
    let shown = green_pixels(&capture(&mut app, &image, 1));
    assert!(shown > 300, "a camera on layers 0 and 1 shows it: {shown} pixels");
    assert_eq!(app.world().resource::<NlstDiagnostics>().traces, 1);
}

#[test]
fn an_object_outside_the_frustum_is_not_traced() {
    let mut app = headless_app();
    let sphere = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.5)).unwrap());
    let green = unlit_sdf(Color::srgb(0.0, 1.0, 0.0));
    app.world_mut().spawn((SdfShape(sphere.clone()), green.clone()));
    let outside = app.world_mut().spawn((SdfShape(sphere.clone()), green, Transform::from_xyz(40.0, 0.0, 0.0))).id();
    let (_, image) =
        spawn_camera(&mut app, 64, 64, Vec3::new(0.0, 0.0, 4.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    let seen = green_pixels(&capture(&mut app, &image, 2));
    assert!(seen > 100, "the object in view shows: {seen} pixels");
    let diagnostics = app.world().resource::<NlstDiagnostics>();
    assert_eq!(diagnostics.traces, 1, "only the object in the frustum is traced");
    assert!(app.world().get::<bevy::camera::primitives::Aabb>(outside).is_some(), "a rigid object has bounds");
    // Moved into view, it is traced again.
    app.world_mut().entity_mut(outside).insert(Transform::from_xyz(1.2, 0.0, 0.0));
    let both = green_pixels(&capture(&mut app, &image, 1));
    assert!(both > seen + 50, "both show: {both} vs {seen} pixels");
    assert_eq!(app.world().resource::<NlstDiagnostics>().traces, 2);
    // With a layer its bounds hold where the layer can take it (the grab's
    // reach up), and out of view it is culled again.
    let rest = *app.world().get::<bevy::camera::primitives::Aabb>(outside).unwrap();
    let grab = Kelvinlet::grab(DVec3::new(0.0, 0.5, 0.0), 0.3, DVec3::new(0.0, 0.3, 0.0));
    app.world_mut().spawn((SdfDeformer::new(Deformer::Kelvinlet(grab), 0), DeformerOf(outside)));
    app.world_mut().entity_mut(outside).insert(Transform::from_xyz(40.0, 0.0, 0.0));
    capture(&mut app, &image, 1);
    let bent = *app.world().get::<bevy::camera::primitives::Aabb>(outside).expect("a bent object has bounds");
    assert!(bent.max().y >= rest.max().y + 0.3 - 1e-4, "the bounds hold the grab's reach: {bent:?} from {rest:?}");
    assert_eq!(app.world().resource::<NlstDiagnostics>().traces, 1);
}

/// Two capsules of one shape, each grabbed by the same brush, the left one
/// (green) in one step, the right one (red) in `right_steps`, drawn with the
/// specialised tracers or only the interpreter.
fn capsules_grabbed_in_steps(specialise: bool, right_steps: u32) -> Image {
    let mut app = headless_app();
    app.insert_resource(NlstSettings { specialise_programs: specialise, ..default() });
    let capsule = SdfNode::capsule(DVec3::new(0.0, -0.4, 0.0), DVec3::new(0.0, 0.4, 0.0), 0.3);
    let capsule = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(capsule).unwrap());
    let grab = Kelvinlet::grab(DVec3::new(0.0, 0.5, 0.0), 0.5, DVec3::new(0.9, 0.6, 0.0));
    for (x, steps, colour) in [(-0.9, 1, Color::srgb(0.0, 1.0, 0.0)), (0.9, right_steps, Color::srgb(1.0, 0.0, 0.0))] {
        let object = app
            .world_mut()
            .spawn((SdfShape(capsule.clone()), unlit_sdf(colour), Transform::from_xyz(x, 0.0, 0.0)))
            .id();
        let layer = Deformer::Kelvinlet(grab.clone().with_steps(steps));
        app.world_mut().spawn((SdfDeformer::new(layer, 0), DeformerOf(object)));
    }
    let (_, image) = spawn_camera(
        &mut app,
        64,
        64,
        Vec3::new(0.0, 0.3, 5.0),
        Vec3::new(0.0, 0.3, 0.0),
        TextureFormat::Rgba8UnormSrgb,
    );
    let expected = if specialise { 2 } else { 0 };
    for _ in 0..600 {
        app.update();
        if app.world().resource::<NlstDiagnostics>().specialised_traces == expected {
            break;
        }
    }
    let shot = capture(&mut app, &image, 1);
    assert_eq!(app.world().resource::<NlstDiagnostics>().specialised_traces, expected);
    shot
}

#[test]
fn a_brush_applied_in_more_steps_gets_a_tracer_of_its_own() {
    // A Kelvinlet's steps are written into its specialised tracer
    // (nlst::gpu::LayerStructure): two objects alike but for them must not
    // share one.
    let interpreted = capsules_grabbed_in_steps(false, 4);
    let specialised = capsules_grabbed_in_steps(true, 4);
    save(&specialised, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_brush_steps.png"));
    let differ = |a: &Image, b: &Image| {
        (0..64).flat_map(|y| (0..64).map(move |x| (x, y))).filter(|&(x, y)| pixel(a, x, y) != pixel(b, x, y)).count()
    };
    let red = (0..64)
        .flat_map(|y| (0..64).map(move |x| (x, y)))
        .filter(|&(x, y)| pixel(&specialised, x, y)[..3] == [255, 0, 0]);
    let green = (0..64)
        .flat_map(|y| (0..64).map(move |x| (x, y)))
        .filter(|&(x, y)| pixel(&specialised, x, y)[..3] == [0, 255, 0]);
    let (red, green) = (red.count(), green.count());
    assert!(red > 80 && green > 80, "both capsules drawn: {green} and {red} pixels");
    // The control: the right capsule grabbed in one step draws otherwise.
    let one_step = capsules_grabbed_in_steps(false, 1);
    let by_steps = differ(&interpreted, &one_step);
    assert!(by_steps > 20, "one step and four must draw different shapes ({by_steps} pixels)");
    let by_tracer = differ(&interpreted, &specialised);
    println!(
        "green {green}, red {red} pixels; one step against four: {by_steps} differ; specialised against interpreted: {by_tracer}"
    );
    assert!(by_tracer <= 8, "{by_tracer} of 4096 pixels differ between the interpreter and the specialised tracers");
}

#[test]
fn specialised_programs_stop_at_their_limit() {
    // One program may be specialised: the other object stays on the
    // interpreter, and both are drawn.
    let (image, specialised) = two_objects_frame_with(NlstSettings { max_specialised_programs: 1, ..default() }, 1);
    assert_eq!(specialised, 1);
    let colours = |c: [u8; 3]| {
        (0..64).flat_map(|y| (0..64).map(move |x| (x, y))).filter(|&(x, y)| pixel(&image, x, y)[..3] == c).count()
    };
    assert!(colours([0, 255, 0]) > 150 && colours([255, 0, 0]) > 50);
}

/// Pixels of the 150° elbow tinted orange (the Flags view's forced-substep
/// mark over an unlit white object), with the given view.
fn orange_pixels(debug_view: NlstDebugView) -> usize {
    let mut app = headless_app();
    app.world_mut().resource_mut::<NlstSettings>().debug_view = debug_view;
    let scene = load_scene("stability/elbow_150");
    spawn_scene(&mut app, &scene, unlit_sdf(Color::WHITE));
    let cam = scene.camera.clone();
    let (_, image) =
        spawn_camera(&mut app, 160, 160, cam.eye.as_vec3(), cam.target.as_vec3(), TextureFormat::Rgba8UnormSrgb);
    let shot = capture(&mut app, &image, 2);
    save(&shot, &format!("{}/plugin_flags_{debug_view:?}.png", env!("CARGO_TARGET_TMPDIR")));
    let data = shot.data.as_ref().unwrap();
    let white = data.chunks_exact(4).filter(|p| p[..3] == [255, 255, 255]).count();
    assert!(white > 300, "{debug_view:?}: the object must be drawn ({white} white pixels)");
    data.chunks_exact(4).filter(|p| p[0] == 255 && (150..240).contains(&p[1]) && p[2] < 180).count()
}

#[test]
fn the_flags_view_shows_forced_substeps_in_orange() {
    // Where the skin folds at the inside of the elbow, NLST's Newton step stays
    // too large down to the smallest substep, and it steps on with forced
    // substeps; the Flags view marks those pixels, the lit view not.
    let flagged = orange_pixels(NlstDebugView::Flags);
    println!("{flagged} pixels marked orange");
    assert!(flagged > 10, "{flagged} pixels marked");
    assert_eq!(orange_pixels(NlstDebugView::None), 0);
}

/// Where the CPU's NLST hits the grabbed-sphere scene through `camera`, at
/// `n × n`, row by row.
fn cpu_hit_mask(scene: &nlst::scene::Scene, camera: nlst::frame::Camera, n: u32) -> Vec<bool> {
    let mut scene = scene.clone();
    scene.camera = camera;
    let frame = scene.prepare().unwrap().render(nlst::trace::Method::Nlst, n);
    frame.pixels.iter().map(|p| p.outcome == nlst::trace::Outcome::Hit).collect()
}

/// Pixels of the `n × n` square at `origin` in `shot` where the SDF shows and
/// the CPU's `mask` does not, or the other way round.
fn mask_differences(shot: &Image, origin: UVec2, n: u32, mask: &[bool]) -> usize {
    (0..n * n)
        .filter(|&i| {
            let p = pixel(shot, origin.x + i % n, origin.y + i / n);
            (p[..3] == [0, 255, 0]) != mask[i as usize]
        })
        .count()
}

#[test]
fn ortho_cameras_trace_sdf_objects_where_the_cpu_says() {
    // Rays from the view's inverse projection: an orthographic camera as tall
    // as the perspective view is at its target, against the CPU's
    // orthographic camera.
    const N: u32 = 64;
    let scene = load_scene("grabbed_sphere");
    let mut app = headless_app();
    spawn_scene(&mut app, &scene, unlit_sdf(Color::srgb(0.0, 1.0, 0.0)));
    // Near and wide, so perspective and orthographic images differ clearly.
    let c = &scene.camera;
    let c = nlst::frame::Camera { eye: c.target + (c.eye - c.target) * 0.55, fov_y_degrees: 75.0, ..c.clone() };
    let height = 2.0 * (c.target - c.eye).length() * (c.fov_y_degrees.to_radians() * 0.5).tan();
    let (camera, image) =
        spawn_camera(&mut app, N, N, c.eye.as_vec3(), c.target.as_vec3(), TextureFormat::Rgba8UnormSrgb);
    app.world_mut().entity_mut(camera).insert(Projection::Orthographic(OrthographicProjection {
        scaling_mode: bevy::camera::ScalingMode::FixedVertical { viewport_height: height as f32 },
        ..OrthographicProjection::default_3d()
    }));
    let shot = capture(&mut app, &image, 3);
    save(&shot, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_ortho.png"));
    let mask = cpu_hit_mask(&scene, c.clone().orthographic(height), N);
    let hits = mask.iter().filter(|&&h| h).count();
    let wrong = mask_differences(&shot, UVec2::ZERO, N, &mask);
    println!("ortho: {wrong} of {} pixels differ from the CPU's orthographic hit mask ({hits} hits)", N * N);
    assert!(hits > 500, "the object must be on screen ({hits} CPU hits)");
    assert!(wrong * 200 <= (N * N) as usize, "{wrong} pixels differ from the CPU");
    // The perspective mask differs: the check tells the projections apart.
    let perspective = mask_differences(&shot, UVec2::ZERO, N, &cpu_hit_mask(&scene, c, N));
    println!("ortho: {perspective} pixels differ from the CPU's perspective hit mask");
    assert!(perspective > 10 * wrong.max(5), "{perspective} pixels differ from the perspective mask");
}

/// A small sphere before a large one on the view's axis, slightly grabbed
/// (so traced by NLST), seen down that axis by an orthographic camera 64
/// pixels square whose rays start `start_ahead` before the eye's plane (its
/// near plane), drawn as normals, traced with `settings`, once `rasterised`
/// of its traces have rasterised starts.
fn ortho_two_lobes(settings: NlstSettings, start_ahead: f32, rasterised: usize) -> (Image, NlstDiagnostics) {
    let mut app = headless_app();
    app.insert_resource(NlstSettings { debug_view: NlstDebugView::Normals, ..settings });
    let lobes = SdfNode::sphere(0.3)
        .translate(DVec3::new(0.0, 0.0, 0.6))
        .union(SdfNode::sphere(0.55).translate(DVec3::new(0.0, 0.0, -0.6)));
    let lobes = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(lobes).unwrap());
    let shape = app.world_mut().spawn((SdfShape(lobes), unlit_sdf(Color::srgb(0.0, 1.0, 0.0)))).id();
    let grab = Kelvinlet::grab(DVec3::new(0.0, 0.55, -0.6), 0.3, DVec3::new(0.0, 0.1, 0.0));
    app.world_mut().spawn((SdfDeformer::new(Deformer::Kelvinlet(grab), 0), DeformerOf(shape)));
    let (camera, image) =
        spawn_camera(&mut app, 64, 64, Vec3::new(0.0, 0.0, 4.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    app.world_mut().entity_mut(camera).insert(Projection::Orthographic(OrthographicProjection {
        scaling_mode: bevy::camera::ScalingMode::FixedVertical { viewport_height: 1.6 },
        near: start_ahead,
        ..OrthographicProjection::default_3d()
    }));
    // Until the tracer without the walk has compiled.
    capture_once(&mut app, &image, |d| d.rasterised_traces == rasterised)
}

#[test]
fn orthographic_views_rasterise_start_points_as_the_walk_finds_them() {
    // An orthographic view's rays are parallel and start on its near plane:
    // its raster orders fragments by their depth along them. Each ray
    // through the small lobe crosses the hull four times, so the nearest
    // entry must be told from the one behind it (with the order reversed the
    // rays meet the large lobe first: its normals differ). The same image as
    // the BVH walk with the near plane before the object, and through the
    // small lobe (whose entries then lie before the plane, clipped: those
    // pixels walk).
    let always = NlstSettings { rasterise_starts_min_pixels: 0, ..default() };
    let walk = NlstSettings { rasterise_starts: false, ..always.clone() };
    for (name, start_ahead) in [("before", 0.0), ("through", 3.4)] {
        let (walked, off) = ortho_two_lobes(walk.clone(), start_ahead, 0);
        let (rasterised, on) = ortho_two_lobes(always.clone(), start_ahead, 1);
        save(&rasterised, &format!("{}/plugin_ortho_rasterised_{name}.png", env!("CARGO_TARGET_TMPDIR")));
        assert_eq!((off.traces, off.rasterised_traces), (1, 0), "{name}: the setting off: no raster");
        assert_eq!((on.traces, on.rasterised_traces), (1, 1), "{name}: the lobes' starts are rasterised");
        let background = pixel(&rasterised, 0, 0);
        let drawn = (0..64 * 64).filter(|&i| pixel(&rasterised, i % 64, i / 64) != background).count();
        assert!(drawn > 1000, "{name}: the lobes are drawn ({drawn} pixels)");
        let differ =
            (0..64 * 64).filter(|&i| pixel(&walked, i % 64, i / 64) != pixel(&rasterised, i % 64, i / 64)).count();
        assert_eq!(differ, 0, "{name}: {differ} of 4096 pixels differ between rasterised and walked start points");
    }
}

#[test]
fn a_camera_sub_viewport_traces_inside_its_rectangle() {
    const N: u32 = 48;
    let scene = load_scene("grabbed_sphere");
    let mut app = headless_app();
    spawn_scene(&mut app, &scene, unlit_sdf(Color::srgb(0.0, 1.0, 0.0)));
    let c = scene.camera.clone();
    let image = Image::new_target_texture(96, 64, TextureFormat::Rgba8UnormSrgb, None);
    let image = app.world_mut().resource_mut::<Assets<Image>>().add(image);
    let origin = UVec2::new(40, 10);
    app.world_mut().spawn((
        Camera3d::default(),
        Camera {
            clear_color: ClearColorConfig::Custom(Color::srgb(0.0, 0.0, 1.0)),
            viewport: Some(bevy::camera::Viewport {
                physical_position: origin,
                physical_size: UVec2::splat(N),
                ..default()
            }),
            ..default()
        },
        Projection::Perspective(PerspectiveProjection { fov: (c.fov_y_degrees as f32).to_radians(), ..default() }),
        bevy::camera::RenderTarget::Image(image.clone().into()),
        Transform::from_translation(c.eye.as_vec3()).looking_at(c.target.as_vec3(), Vec3::Y),
        Tonemapping::None,
        DebandDither::Disabled,
        Msaa::Off,
    ));
    let shot = capture(&mut app, &image, 3);
    save(&shot, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_sub_viewport.png"));
    let mask = cpu_hit_mask(&scene, c, N);
    let hits = mask.iter().filter(|&&h| h).count();
    let wrong = mask_differences(&shot, origin, N, &mask);
    let outside = green_pixels(&shot)
        - (0..N * N).filter(|&i| pixel(&shot, origin.x + i % N, origin.y + i / N)[..3] == [0, 255, 0]).count();
    println!(
        "sub-viewport: {wrong} of {} pixels differ from the CPU ({hits} hits), {outside} SDF pixels outside",
        N * N
    );
    assert!(hits > 300, "the object must be on screen ({hits} CPU hits)");
    assert!(wrong * 200 <= (N * N) as usize, "{wrong} pixels differ from the CPU");
    assert_eq!(outside, 0, "nothing is drawn outside the viewport");
}

#[test]
fn an_object_far_from_the_origin_draws_as_the_cpu_places_it() {
    // A million units out f32 steps by 0.0625, about a pixel here. The object
    // is turned, so its world-to-object map in f32 would lose that much: rays
    // start at the eye rebased into the object's space in f64 instead. The CPU
    // traces the same f32 transforms in f64 (`render_placed`).
    const N: u32 = 64;
    let scene = load_scene("grabbed_sphere");
    let prepared = scene.clone().prepare().unwrap();
    let c = &scene.camera;
    let turn = Quat::from_rotation_y(0.7) * Quat::from_rotation_x(0.3);
    for offset in [Vec3::ZERO, Vec3::new(1.0e6, -0.7e6, 0.9e6)] {
        let object = Transform { translation: offset + Vec3::new(0.137, 0.051, -0.093), rotation: turn, ..default() };
        // The camera where the scene's camera is, relative to the object.
        let view = object * Transform::from_translation(c.eye.as_vec3()).looking_at(c.target.as_vec3(), Vec3::Y);
        let mut app = headless_app();
        let shape = spawn_scene(&mut app, &scene, unlit_sdf(Color::srgb(0.0, 1.0, 0.0)));
        app.world_mut().entity_mut(shape).insert(object);
        let (camera, image) = spawn_camera(&mut app, N, N, Vec3::ZERO, Vec3::NEG_Z, TextureFormat::Rgba8UnormSrgb);
        app.world_mut().entity_mut(camera).insert(view);
        let shot = capture(&mut app, &image, 3);
        save(&shot, &format!("{}/plugin_far_{}.png", env!("CARGO_TARGET_TMPDIR"), offset.x));
        // The CPU, in f64 from the same f32 numbers.
        let eye = view.translation.as_dvec3();
        let camera = nlst::frame::Camera {
            eye,
            target: eye + view.forward().as_vec3().as_dvec3(),
            up: view.up().as_vec3().as_dvec3(),
            ..c.clone()
        };
        let m = object.to_matrix().to_cols_array().map(f64::from);
        let placement = nlst::trace::Placement {
            world_from_object: nlst::glam::DAffine3::from_mat4(nlst::glam::DMat4::from_cols_array(&m)),
        };
        let frame = nlst::frame::Frame::render_placed(
            &prepared.target(),
            &placement,
            &camera,
            N,
            N,
            nlst::trace::Method::Nlst,
            &scene.trace,
        );
        let mask: Vec<bool> = frame.pixels.iter().map(|p| p.outcome == nlst::trace::Outcome::Hit).collect();
        let wrong = mask_differences(&shot, UVec2::ZERO, N, &mask);
        let hits = mask.iter().filter(|&&h| h).count();
        println!("object and camera at {offset}: {wrong} of {} pixels differ from the CPU ({hits} hits)", N * N);
        assert!(hits > 500);
        assert!(wrong * 400 <= (N * N) as usize, "at {offset}: {wrong} pixels differ from the CPU");
    }
}

#[test]
fn a_shape_far_out_inside_its_own_sdf_draws_as_the_cpu_traces_it() {
    // Not a placement: the asset itself holds the shape 5·10⁵ units out, and
    // its grab effector's centre with it. The plugin traces it rebased (the
    // program, layers and hull in a space whose origin is the shape's
    // centre: docs/design.md, "Rebased objects"); the CPU traces the scene as
    // written, in f64. Every number is one f32 holds exactly. Also a ray cast
    // (the CPU path through the same rebased state) finds the surface where
    // the image shows it.
    const N: u32 = 64;
    let path = format!("{}/assets/tests/far_inside_its_sdf.ron", env!("CARGO_MANIFEST_DIR"));
    let scene = nlst::scene::Scene::load(path).unwrap();
    let prepared = scene.clone().prepare().unwrap();
    let c = &scene.camera;
    let mut app = headless_app();
    let shape = spawn_scene(&mut app, &scene, unlit_sdf(Color::srgb(0.0, 1.0, 0.0)));
    let (_, image) = spawn_camera(&mut app, N, N, c.eye.as_vec3(), c.target.as_vec3(), TextureFormat::Rgba8UnormSrgb);
    let shot = capture(&mut app, &image, 3);
    save(&shot, &format!("{}/plugin_far_inside_its_sdf.png", env!("CARGO_TARGET_TMPDIR")));
    let frame = prepared.render(nlst::trace::Method::Nlst, N);
    let mask: Vec<bool> = frame.pixels.iter().map(|p| p.outcome == nlst::trace::Outcome::Hit).collect();
    let wrong = mask_differences(&shot, UVec2::ZERO, N, &mask);
    let hits = mask.iter().filter(|&&h| h).count();
    println!("a shape 5e5 out inside its SDF: {wrong} of {} pixels differ from the CPU ({hits} hits)", N * N);
    assert!(hits > 500);
    assert!(wrong * 400 <= (N * N) as usize, "{wrong} pixels differ from the CPU");

    // The ray cast through the middle pixel meets the surface the CPU meets.
    let centre = frame.pixels[(N / 2 * N + N / 2) as usize];
    assert_eq!(centre.outcome, nlst::trace::Outcome::Hit);
    let ray = c.ray(N / 2, N / 2, N, N);
    let mut state: bevy::ecs::system::SystemState<bevy_nlst::ray_cast::SdfRayCast> =
        bevy::ecs::system::SystemState::new(app.world_mut());
    let ray3 = Ray3d::new(ray.origin.as_vec3(), Dir3::new(ray.dir.as_vec3()).unwrap());
    let hit =
        state.get_mut(app.world_mut()).unwrap().cast_ray(ray3, &bevy_nlst::ray_cast::SdfRayCastSettings::default());
    let (entity, hit) = hit.expect("the ray cast meets the shape");
    assert_eq!(entity, shape);
    println!("ray cast at {} against the CPU's t {}", hit.distance, centre.t);
    assert!((hit.distance as f64 - centre.t).abs() < 1e-3, "{} against {}", hit.distance, centre.t);
}

#[test]
fn a_jittered_projection_moves_sdf_objects_with_the_meshes() {
    // TAA's jitter (`TemporalJitter`) shifts the projection by a subpixel
    // offset: the mirrored mesh and SDF spheres of the lighting test, both
    // shifted half a pixel up, must still agree, and differ from the
    // unjittered frame.
    let unjittered = lit_scene(500.0, Look::PLAIN);
    let jittered = lit_scene_with(500.0, Look::PLAIN, Some(Vec2::new(0.0, 0.5)));
    let mask = |shot: &Image, x: u32, y: u32| pixel(shot, x, y)[..3] != [0, 0, 255];
    let n = jittered.width();
    let mirror_mismatch = |sdf: &Image, mesh: &Image| {
        (0..n)
            .flat_map(|y| (n / 2..n).map(move |x| (x, y)))
            .filter(|&(x, y)| mask(sdf, x, y) != mask(mesh, n - 1 - x, y))
            .count()
    };
    let agree = mirror_mismatch(&jittered, &jittered);
    let moved = mirror_mismatch(&jittered, &unjittered);
    println!(
        "jitter: SDF and mesh silhouettes differ on {agree} pixels jittered together, {moved} with the mesh unjittered"
    );
    assert!(agree * 4 < moved.max(1), "the SDF must move with the jittered meshes: {agree} vs {moved}");
    let (mean, _, _) = mirror_difference(&jittered, &jittered);
    assert!(mean <= 2.0, "jittered SDF and mesh differ by a mean {mean:.2}/255");
}

/// What the effector image tests share: the grabbed-sphere scene, its
/// Kelvinlet and grab, and an app with its sphere (unlit green), a camera on
/// it, and an effector of the same brush resting at its centre.
struct GrabbedSphere {
    scene: nlst::scene::Scene,
    center: Vec3,
    displacement: Vec3,
    app: App,
    shape: Entity,
    image: Handle<Image>,
}

const EFFECTOR_VIEW: u32 = 64;

fn grabbed_sphere_app() -> GrabbedSphere {
    grabbed_sphere_app_with(|_| {})
}

/// As [`grabbed_sphere_app`], `setup` run before the app is finished.
fn grabbed_sphere_app_with(setup: impl FnOnce(&mut App)) -> GrabbedSphere {
    let scene = load_scene("grabbed_sphere");
    let Deformer::Kelvinlet(k) = &scene.deformations.layers[0] else { panic!("a Kelvinlet scene") };
    let KelvinletBrush::Grab { displacement } = k.brush else { panic!("a grab") };
    let mut app = support::app::headless_app_with(setup);
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(scene.shape.clone()).unwrap());
    let shape = app.world_mut().spawn((SdfShape(sdf), unlit_sdf(Color::srgb(0.0, 1.0, 0.0)))).id();
    let c = &scene.camera;
    let n = EFFECTOR_VIEW;
    let (_, image) = spawn_camera(&mut app, n, n, c.eye.as_vec3(), c.target.as_vec3(), TextureFormat::Rgba8UnormSrgb);
    GrabbedSphere { center: k.center.as_vec3(), displacement: displacement.as_vec3(), scene, app, shape, image }
}

impl GrabbedSphere {
    /// An effector of the scene's brush.
    fn effector(&self) -> KelvinletEffector {
        let Deformer::Kelvinlet(k) = &self.scene.deformations.layers[0] else { unreachable!() };
        KelvinletEffector { radius: k.radius as f32, poisson_ratio: k.poisson_ratio as f32, ..default() }
    }

    /// Asserts that `at_rest` shows the plain sphere and `moved` the grabbed
    /// one, where the CPU's NLST says, and that the two differ.
    fn assert_rest_and_grab(&self, label: &str, at_rest: &Image, moved: &Image) {
        let n = EFFECTOR_VIEW;
        let grabbed = cpu_hit_mask(&self.scene, self.scene.camera.clone(), n);
        let mut sphere = self.scene.clone();
        sphere.deformations = nlst::deform::DeformStack::default();
        let plain = cpu_hit_mask(&sphere, self.scene.camera.clone(), n);
        let rest_wrong = mask_differences(at_rest, UVec2::ZERO, n, &plain);
        let moved_wrong = mask_differences(moved, UVec2::ZERO, n, &grabbed);
        let changed = (0..n * n).filter(|&i| plain[i as usize] != grabbed[i as usize]).count();
        println!(
            "{label}: at rest {rest_wrong}, moved {moved_wrong} pixels off the CPU; its masks differ on {changed}"
        );
        assert!(changed > 100, "{label}: the grab must change the surface ({changed} pixels)");
        assert!(rest_wrong * 200 <= (n * n) as usize, "{label}: at rest {rest_wrong} pixels off the plain sphere");
        assert!(moved_wrong * 200 <= (n * n) as usize, "{label}: moved {moved_wrong} pixels off the CPU");
    }
}

#[test]
fn an_effector_entity_bends_its_shape_by_its_transform_where_the_cpu_says() {
    // A KelvinletEffector child of the grabbed-sphere scene's sphere, resting
    // at the scene's brush centre and then moved by its Transform by the
    // scene's displacement: the same Kelvinlet as the scene file, so the GPU
    // image must match the CPU's NLST of the scene; at rest, the sphere.
    let mut s = grabbed_sphere_app();
    let effector = (s.effector(), Transform::from_translation(s.center), DeformerOf(s.shape), ChildOf(s.shape));
    let brush = s.app.world_mut().spawn(effector).id();
    let at_rest = capture(&mut s.app, &s.image, 3);
    s.app.world_mut().entity_mut(brush).insert(Transform::from_translation(s.center + s.displacement));
    let moved = capture(&mut s.app, &s.image, 3);
    save(&moved, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_effector.png"));
    let layer = s.app.world().get::<SdfDeformer>(brush).unwrap();
    let Deformer::Kelvinlet(written) = &layer.deformer else { panic!("the effector writes a Kelvinlet") };
    let KelvinletBrush::Grab { displacement: d } = written.brush else { panic!("a grab") };
    let close = |a: DVec3, b: Vec3| (a - b.as_dvec3()).length() < 1e-6;
    assert!(close(written.center, s.center) && close(d, s.displacement), "{written:?}");
    s.assert_rest_and_grab("effector", &at_rest, &moved);
}

#[test]
fn effectors_read_their_motion_in_the_shapes_space() {
    // A turned, scaled and moved shape; effectors placed in the world. The
    // brush is the motion since rest in the shape's local space: a move along
    // world x is a move along local −y over the scale, a turn about world z
    // the same turn, a uniform scale a growth rate, a stretch a pinch.
    let mut app = headless_app();
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(1.0)).unwrap());
    let placed = Transform::from_xyz(3.0, 0.0, 0.0)
        .with_rotation(Quat::from_rotation_z(std::f32::consts::FRAC_PI_2))
        .with_scale(Vec3::splat(2.0));
    let shape = app.world_mut().spawn((SdfShape(sdf), placed)).id();
    let at = placed.transform_point(Vec3::new(0.0, 1.0, 0.0));
    let mut spawn = |brush| {
        let effector = KelvinletEffector { brush, radius: 0.4, ..default() };
        app.world_mut().spawn((effector, Transform::from_translation(at), DeformerOf(shape))).id()
    };
    let (grab, twist, scale, pinch) = (
        spawn(EffectorBrush::Grab),
        spawn(EffectorBrush::Twist),
        spawn(EffectorBrush::Scale),
        spawn(EffectorBrush::Pinch),
    );
    for _ in 0..3 {
        app.update();
    }
    let moves = [
        (grab, Transform::from_translation(at + Vec3::new(0.6, 0.0, 0.0))),
        (twist, Transform::from_translation(at).with_rotation(Quat::from_rotation_z(0.5))),
        (scale, Transform::from_translation(at).with_scale(Vec3::splat(1.2))),
        (pinch, Transform::from_translation(at).with_scale(Vec3::new(1.3, 1.0, 0.7))),
    ];
    for (entity, transform) in moves {
        app.world_mut().entity_mut(entity).insert(transform);
    }
    for _ in 0..2 {
        app.update();
    }
    let brush = |e: Entity| {
        let Deformer::Kelvinlet(k) = &app.world().get::<SdfDeformer>(e).unwrap().deformer else { panic!() };
        assert!((k.center - DVec3::new(0.0, 1.0, 0.0)).length() < 1e-5, "centre {:?}", k.center);
        k.brush.clone()
    };
    let close = |a: DVec3, b: DVec3| (a - b).length() < 1e-5;
    let KelvinletBrush::Grab { displacement } = brush(grab) else { panic!() };
    assert!(close(displacement, DVec3::new(0.0, -0.3, 0.0)), "grab {displacement:?}");
    let KelvinletBrush::Twist { rotation } = brush(twist) else { panic!() };
    assert!(close(rotation, DVec3::new(0.0, 0.0, 0.5)), "twist {rotation:?}");
    let KelvinletBrush::Scale { rate } = brush(scale) else { panic!() };
    assert!((rate - 0.2).abs() < 1e-5, "scale {rate}");
    let KelvinletBrush::Pinch { strain } = brush(pinch) else { panic!() };
    // World x and y are the shape's −y and x: the stretch along world x is
    // along the shape's y.
    let expected = nlst::glam::DMat3::from_diagonal(DVec3::new(0.0, 0.3, -0.3));
    assert!(strain.abs_diff_eq(expected, 1e-5), "pinch {strain:?}");
}

#[test]
fn an_effector_animated_by_an_animation_player_moves_the_surface() {
    // The effector's Transform driven by an AnimationClip (a translation
    // curve from the grabbed-sphere scene's brush centre to centre plus
    // displacement), seeked to its start and its end: the images match the
    // CPU's NLST of the plain sphere and of the grabbed-sphere scene.
    use bevy::animation::{AnimatedBy, AnimationTargetId, animated_field};
    let mut s = grabbed_sphere_app();
    let (rest, moved) = (s.center, s.center + s.displacement);
    let name = Name::new("brush");
    let target = AnimationTargetId::from_name(&name);
    let mut clip = AnimationClip::default();
    let curve = AnimatableKeyframeCurve::new([(0.0, rest), (1.0, moved)]).unwrap();
    clip.add_curve_to_target(target, AnimatableCurve::new(animated_field!(Transform::translation), curve));
    let clip = s.app.world_mut().resource_mut::<Assets<AnimationClip>>().add(clip);
    let (graph, node) = AnimationGraph::from_clip(clip);
    let graph = s.app.world_mut().resource_mut::<Assets<AnimationGraph>>().add(graph);
    let mut player = AnimationPlayer::default();
    player.play(node).pause().seek_to(0.0);
    let player = s.app.world_mut().spawn((player, AnimationGraphHandle(graph))).id();
    let effector = (s.effector(), Transform::from_translation(rest), DeformerOf(s.shape), ChildOf(s.shape));
    let brush = s.app.world_mut().spawn(effector).insert((name, target, AnimatedBy(player))).id();
    let start = capture(&mut s.app, &s.image, 3);
    s.app.world_mut().get_mut::<AnimationPlayer>(player).unwrap().animation_mut(node).unwrap().seek_to(1.0);
    let end = capture(&mut s.app, &s.image, 3);
    let at = s.app.world().get::<Transform>(brush).unwrap().translation;
    assert!(at.distance(moved) < 1e-5, "the clip moved the effector to {at}");
    s.assert_rest_and_grab("effector animation", &start, &end);
}

/// The light of a shadow scene.
#[derive(Clone, Copy, Debug, PartialEq)]
enum ShadowLight {
    Directional,
    Point,
    Spot,
}

/// A light with shadows whose direction or place has no x component (a
/// directional light's one cascade, a point light, a spot light), with small
/// shadow maps.
fn spawn_shadow_light(app: &mut App, light: ShadowLight) {
    use bevy::light::{CascadeShadowConfigBuilder, DirectionalLightShadowMap, PointLightShadowMap};
    app.world_mut().insert_resource(DirectionalLightShadowMap { size: 512 });
    app.world_mut().insert_resource(PointLightShadowMap { size: 256 });
    match light {
        ShadowLight::Directional => {
            app.world_mut().spawn((
                DirectionalLight { illuminance: 5_000.0, shadow_maps_enabled: true, ..default() },
                Transform::from_xyz(0.0, 4.0, -1.5).looking_at(Vec3::ZERO, Vec3::Y),
                CascadeShadowConfigBuilder { num_cascades: 1, maximum_distance: 15.0, ..default() }.build(),
            ));
        }
        ShadowLight::Point => {
            app.world_mut().spawn((
                PointLight { intensity: 2_000_000.0, range: 30.0, shadow_maps_enabled: true, ..default() },
                Transform::from_xyz(0.0, 2.5, -0.5),
            ));
        }
        ShadowLight::Spot => {
            app.world_mut().spawn((
                SpotLight {
                    intensity: 4_000_000.0,
                    range: 30.0,
                    outer_angle: 1.2,
                    inner_angle: 1.0,
                    shadow_maps_enabled: true,
                    ..default()
                },
                Transform::from_xyz(0.0, 3.0, -1.0).looking_at(Vec3::new(0.0, -0.9, 0.5), Vec3::Z),
            ));
        }
    }
}

/// A mirror scene for shadows: an SDF sphere (x > 0) and a mesh sphere of
/// the same size (x < 0), both unlit red, above a lit grey mesh floor, under a
/// light with shadows whose direction or place has no x component, seen by a
/// camera on the plane x = 0. Without ambient light the floor is black where
/// a sphere shadows it. `sdf_casts`: false gives the SDF `NotShadowCaster`.
fn shadow_scene(light: ShadowLight, sdf_casts: bool) -> (Image, NlstDiagnostics) {
    use bevy::light::NotShadowCaster;
    const W: u32 = 128;
    const H: u32 = 96;
    let mut app = headless_app();
    app.world_mut().insert_resource(GlobalAmbientLight { brightness: 0.0, ..default() });
    let red = Color::srgb(1.0, 0.0, 0.0);
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.6)).unwrap());
    let sphere = app.world_mut().spawn((SdfShape(sdf), unlit_sdf(red), Transform::from_xyz(1.3, 0.0, 0.0))).id();
    if !sdf_casts {
        app.world_mut().entity_mut(sphere).insert(NotShadowCaster);
    }
    let mut materials = app.world_mut().resource_mut::<Assets<StandardMaterial>>();
    let unlit_red = materials.add(StandardMaterial { base_color: red, unlit: true, ..default() });
    let grey = materials.add(StandardMaterial {
        base_color: Color::srgb(0.7, 0.7, 0.7),
        perceptual_roughness: 1.0,
        ..default()
    });
    let mut meshes = app.world_mut().resource_mut::<Assets<Mesh>>();
    let ball = meshes.add(Sphere::new(0.6).mesh().uv(128, 64));
    let floor = meshes.add(Plane3d::default().mesh().size(10.0, 10.0));
    app.world_mut().spawn((Mesh3d(ball), MeshMaterial3d(unlit_red), Transform::from_xyz(-1.3, 0.0, 0.0)));
    app.world_mut().spawn((Mesh3d(floor), MeshMaterial3d(grey), Transform::from_xyz(0.0, -0.9, 0.0)));
    spawn_shadow_light(&mut app, light);
    let (_, image) = spawn_camera(
        &mut app,
        W,
        H,
        Vec3::new(0.0, 3.5, 5.0),
        Vec3::new(0.0, -0.9, 0.0),
        TextureFormat::Rgba8UnormSrgb,
    );
    // Bevy's own shadow pipelines for a new light can take a few frames.
    let shot = capture(&mut app, &image, 8);
    let name = format!("plugin_shadow_{light:?}{}", if sdf_casts { "" } else { "_no_sdf_caster" });
    save(&shot, &format!("{}/{name}.png", env!("CARGO_TARGET_TMPDIR")));
    (shot, app.world().resource::<NlstDiagnostics>().clone())
}

/// Over the floor pixels whose mirror image is floor too: how many pairs
/// agree on being in shadow, how many pairs, and how many shadowed floor
/// pixels each half has (SDF half, mesh half). A floor pixel is shadowed
/// below half the brightness of the lit floor (its 90th percentile).
fn shadow_mask_agreement(shot: &Image) -> (usize, usize, usize, usize) {
    let (w, h) = (shot.width(), shot.height());
    let brightness = |p: [u8; 4]| p[0] as u32 + p[1] as u32 + p[2] as u32;
    // Floor: neither the red spheres nor the blue clear colour.
    let red = |p: [u8; 4]| p[0] > 150 && p[1] < 60 && p[2] < 60;
    let blue = |p: [u8; 4]| p[2] > 200 && p[0] < 40 && p[1] < 40;
    let floor = |p: [u8; 4]| !red(p) && !blue(p);
    let mut levels: Vec<u32> = (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .map(|(x, y)| pixel(shot, x, y))
        .filter(|&p| floor(p))
        .map(brightness)
        .collect();
    levels.sort_unstable();
    let lit = levels.get(levels.len() * 9 / 10).copied().unwrap_or(0);
    let shadowed = |p: [u8; 4]| brightness(p) * 2 < lit;
    let (mut agree, mut pairs, mut sdf_shadow, mut mesh_shadow) = (0, 0, 0, 0);
    for y in 0..h {
        for x in w / 2..w {
            let (a, b) = (pixel(shot, x, y), pixel(shot, w - 1 - x, y));
            if !floor(a) || !floor(b) {
                continue;
            }
            pairs += 1;
            agree += (shadowed(a) == shadowed(b)) as usize;
            sdf_shadow += shadowed(a) as usize;
            mesh_shadow += shadowed(b) as usize;
        }
    }
    (agree, pairs, sdf_shadow, mesh_shadow)
}

#[test]
fn sdf_objects_cast_shadows_onto_meshes_as_meshes_do() {
    // Each light's shadow views: a directional light's cascade (orthographic),
    // a point light's six cube faces, a spot light's one view (perspective).
    for light in [ShadowLight::Directional, ShadowLight::Point, ShadowLight::Spot] {
        let (shot, diagnostics) = shadow_scene(light, true);
        let (agree, pairs, sdf_shadow, mesh_shadow) = shadow_mask_agreement(&shot);
        let agreement = agree as f64 / pairs.max(1) as f64;
        println!(
            "{light:?} light: shadow masks agree on {:.2}% of {pairs} floor pixel pairs (shadowed: SDF side {sdf_shadow}, \
             mesh side {mesh_shadow}); {} shadow traces",
            100.0 * agreement,
            diagnostics.shadow_traces
        );
        assert!(pairs > 4000, "the floor must fill the view ({pairs} pairs)");
        assert!(mesh_shadow > 150, "the mesh sphere must cast a visible shadow ({mesh_shadow} pixels)");
        assert!(diagnostics.shadow_traces > 0, "the SDF sphere is traced into the shadow maps");
        assert!(agreement >= 0.99, "{light:?}: the SDF's shadow differs from the mesh's: {:.2}%", 100.0 * agreement);
        // The control: without the SDF in the shadow maps the check fails.
        let (shot, diagnostics) = shadow_scene(light, false);
        let (agree, pairs, sdf_shadow, mesh_shadow) = shadow_mask_agreement(&shot);
        let control = agree as f64 / pairs.max(1) as f64;
        println!(
            "{light:?} light, the SDF a NotShadowCaster: {:.2}% agree (shadowed: SDF side {sdf_shadow}, mesh side \
             {mesh_shadow})",
            100.0 * control
        );
        assert_eq!(diagnostics.shadow_traces, 0, "a NotShadowCaster is not traced into shadow maps");
        assert!(mesh_shadow > 150, "the mesh sphere still casts ({mesh_shadow} pixels)");
        assert!(control < 0.99, "without the SDF's shadow the check must fail ({:.2}%)", 100.0 * control);
    }
}

#[test]
fn objects_are_traced_only_into_the_shadow_views_across_them() {
    // A directional light's four cascades each cover a slice of the
    // camera's view; a point light's six faces each a sixth of its
    // surroundings. A sphere near the camera and one far down the view,
    // unbent or bent by a grab (their bounds are known on the CPU either
    // way: the grab's reach), are each traced into the views across them
    // alone, and each still into one at least (as Bevy culls meshes per
    // cascade); the shadows themselves are checked against the meshes' by
    // `sdf_objects_cast_shadows_onto_meshes_as_meshes_do`.
    use bevy::light::CascadeShadowConfigBuilder;
    let traces = |light: ShadowLight, bent: bool| {
        let mut app = headless_app();
        let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.5)).unwrap());
        for z in [0.0, -40.0] {
            let shape = app
                .world_mut()
                .spawn((SdfShape(sdf.clone()), SdfMaterial::default(), Transform::from_xyz(0.0, 0.0, z)))
                .id();
            if bent {
                let grab = Kelvinlet::grab(DVec3::new(0.0, 0.5, 0.0), 0.3, DVec3::new(0.1, 0.2, 0.0));
                app.world_mut().spawn((SdfDeformer::new(Deformer::Kelvinlet(grab), 0), DeformerOf(shape)));
            }
        }
        match light {
            ShadowLight::Directional => app.world_mut().spawn((
                DirectionalLight { shadow_maps_enabled: true, ..default() },
                Transform::from_xyz(0.0, 10.0, 0.0).looking_at(Vec3::ZERO, Vec3::Z),
                CascadeShadowConfigBuilder {
                    num_cascades: 4,
                    first_cascade_far_bound: 8.0,
                    maximum_distance: 60.0,
                    ..default()
                }
                .build(),
            )),
            _ => app.world_mut().spawn((
                PointLight { range: 100.0, shadow_maps_enabled: true, ..default() },
                Transform::from_xyz(0.0, 0.0, 3.0),
            )),
        };
        let (_, image) = spawn_camera(
            &mut app,
            64,
            64,
            Vec3::new(0.0, 1.0, 4.0),
            Vec3::new(0.0, 0.0, -40.0),
            TextureFormat::Rgba8UnormSrgb,
        );
        capture(&mut app, &image, 6);
        let d = app.world().resource::<NlstDiagnostics>().clone();
        (d.traces, d.shadow_traces)
    };
    for bent in [false, true] {
        let (seen, cascades) = traces(ShadowLight::Directional, bent);
        let (_, faces) = traces(ShadowLight::Point, bent);
        println!(
            "2 spheres (bent: {bent}): {seen} camera traces; {cascades} traces into 4 cascades, {faces} into a point light's 6 faces"
        );
        assert_eq!(seen, 2, "the camera sees both spheres");
        assert!((2..8).contains(&cascades), "{cascades} cascade traces: each sphere in the cascades across it");
        // Each sphere lies in one face (the near one in front of the light,
        // the far one down the -z face's axis).
        assert!((2..12).contains(&faces), "{faces} face traces: each sphere in the faces across it");
    }
}

#[test]
fn a_deformed_object_is_culled_by_where_its_deformation_can_take_it() {
    // A sphere whose side a Kelvinlet grab pulls into a view that its rest
    // place is outside of: it is traced, and drawn where the CPU says. The
    // same sphere unbent is culled (its rest place is out of view), and so
    // is a bent one behind the camera.
    const N: u32 = 64;
    let grab = Kelvinlet::grab(DVec3::new(0.5, 0.0, 0.0), 0.4, DVec3::new(1.2, 0.0, 0.0)).with_steps(4);
    let camera = nlst::frame::Camera::look_at(DVec3::new(2.6, 0.0, 3.0), DVec3::new(2.6, 0.0, 0.0));
    let run = |bent: bool, behind: bool| {
        let mut app = headless_app();
        let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.5)).unwrap());
        let mut places = vec![Vec3::ZERO];
        if behind {
            places.push(Vec3::new(2.6, 0.0, 8.0));
        }
        for at in places {
            let shape = app
                .world_mut()
                .spawn((SdfShape(sdf.clone()), unlit_sdf(Color::srgb(0.0, 1.0, 0.0)), Transform::from_translation(at)))
                .id();
            if bent {
                app.world_mut().spawn((SdfDeformer::new(Deformer::Kelvinlet(grab.clone()), 0), DeformerOf(shape)));
            }
        }
        let (_, image) =
            spawn_camera(&mut app, N, N, camera.eye.as_vec3(), camera.target.as_vec3(), TextureFormat::Rgba8UnormSrgb);
        let shot = capture(&mut app, &image, 4);
        (shot, app.world().resource::<NlstDiagnostics>().traces)
    };
    let (shot, traces) = run(true, true);
    save(&shot, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_culled_by_deformation.png"));
    let mut scene = load_scene("grabbed_sphere");
    scene.shape = SdfNode::sphere(0.5);
    scene.deformations = nlst::deform::DeformStack::new(vec![Deformer::Kelvinlet(grab.clone())]);
    let mask = cpu_hit_mask(&scene, camera.clone(), N);
    let shown = mask.iter().filter(|&&h| h).count();
    let wrong = mask_differences(&shot, UVec2::ZERO, N, &mask);
    let (_, unbent) = run(false, false);
    println!("the pulled side: {shown} pixels on the CPU, {wrong} apart on the GPU; {traces} traces; unbent {unbent}");
    assert!(shown > 30, "the pulled side must reach into the view ({shown} pixels)");
    assert!(wrong * 20 <= shown, "{wrong} of {shown} pixels off the CPU");
    assert_eq!(traces, 1, "the bent sphere in view is traced, the one behind the camera not");
    assert_eq!(unbent, 0, "the unbent sphere's rest place is out of view");
    // Posed anew while culled, then back in view: drawn at its last pose.
    let mut app = headless_app();
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.5)).unwrap());
    let shape = app
        .world_mut()
        .spawn((SdfShape(sdf), unlit_sdf(Color::srgb(0.0, 1.0, 0.0)), Transform::from_xyz(0.0, 0.0, 8.0)))
        .id();
    let layer = app.world_mut().spawn((SdfDeformer::new(Deformer::Kelvinlet(grab.clone()), 0), DeformerOf(shape))).id();
    let (_, image) =
        spawn_camera(&mut app, N, N, camera.eye.as_vec3(), camera.target.as_vec3(), TextureFormat::Rgba8UnormSrgb);
    capture(&mut app, &image, 3);
    let mut last = grab.clone();
    for reach in [0.6, 0.9, 1.4] {
        last = Kelvinlet::grab(grab.center, grab.radius, DVec3::new(reach, 0.2, 0.0)).with_steps(4);
        app.world_mut().get_mut::<SdfDeformer>(layer).unwrap().deformer = Deformer::Kelvinlet(last.clone());
        capture(&mut app, &image, 1);
        assert_eq!(app.world().resource::<NlstDiagnostics>().traces, 0, "behind the camera it is culled");
    }
    app.world_mut().entity_mut(shape).insert(Transform::IDENTITY);
    let shot = capture(&mut app, &image, 2);
    scene.deformations = nlst::deform::DeformStack::new(vec![Deformer::Kelvinlet(last)]);
    let mask = cpu_hit_mask(&scene, camera.clone(), N);
    let shown = mask.iter().filter(|&&h| h).count();
    let wrong = mask_differences(&shot, UVec2::ZERO, N, &mask);
    println!("posed while culled, then in view: {shown} pixels on the CPU, {wrong} apart on the GPU");
    assert!(shown > 60 && wrong * 20 <= shown, "{wrong} of {shown} pixels off the CPU's last pose");
}

/// What shadows the SDF box in [`receiving_scene`].
#[derive(Clone, Copy, Debug, PartialEq)]
enum Caster {
    Mesh,
    Sdf,
}

/// A mirror scene for receiving shadows: a lit grey SDF box (x > 0) and a
/// mesh box of the same size and material (x < 0), each with a sphere above
/// it (the mesh box's a mesh, the SDF box's `caster`), all under a light
/// with shadows whose direction or place has no x component. `receives`:
/// false gives the SDF box `NotShadowReceiver`.
fn receiving_scene(light: ShadowLight, caster: Caster, receives: bool) -> Image {
    use bevy::light::NotShadowReceiver;
    const N: u32 = 128;
    let mut app = headless_app();
    app.world_mut().insert_resource(GlobalAmbientLight { brightness: 100.0, ..default() });
    let (grey, red) = (Color::srgb(0.7, 0.7, 0.7), Color::srgb(1.0, 0.0, 0.0));
    let half = Vec3::new(1.1, 0.15, 1.1);
    let mut sdfs = app.world_mut().resource_mut::<Assets<Sdf>>();
    let slab = sdfs.add(Sdf::new(SdfNode::cuboid(half.as_dvec3())).unwrap());
    let ball = sdfs.add(Sdf::new(SdfNode::sphere(0.45)).unwrap());
    let sdf_box = app
        .world_mut()
        .spawn((
            SdfShape(slab),
            SdfMaterial { base_color: grey, perceptual_roughness: 1.0, ..default() },
            Transform::from_xyz(1.3, -0.6, 0.0),
        ))
        .id();
    if !receives {
        app.world_mut().entity_mut(sdf_box).insert(NotShadowReceiver);
    }
    let mut materials = app.world_mut().resource_mut::<Assets<StandardMaterial>>();
    let unlit_red = materials.add(StandardMaterial { base_color: red, unlit: true, ..default() });
    let lit_grey = materials.add(StandardMaterial { base_color: grey, perceptual_roughness: 1.0, ..default() });
    let mut meshes = app.world_mut().resource_mut::<Assets<Mesh>>();
    let mesh_ball = meshes.add(Sphere::new(0.45).mesh().uv(128, 64));
    let mesh_box = meshes.add(Cuboid::from_size(2.0 * half));
    app.world_mut().spawn((Mesh3d(mesh_box), MeshMaterial3d(lit_grey), Transform::from_xyz(-1.3, -0.6, 0.0)));
    app.world_mut().spawn((
        Mesh3d(mesh_ball.clone()),
        MeshMaterial3d(unlit_red.clone()),
        Transform::from_xyz(-1.3, 0.3, 0.0),
    ));
    match caster {
        Caster::Mesh => {
            app.world_mut().spawn((Mesh3d(mesh_ball), MeshMaterial3d(unlit_red), Transform::from_xyz(1.3, 0.3, 0.0)));
        }
        Caster::Sdf => {
            app.world_mut().spawn((SdfShape(ball), unlit_sdf(red), Transform::from_xyz(1.3, 0.3, 0.0)));
        }
    }
    spawn_shadow_light(&mut app, light);
    let (_, image) = spawn_camera(
        &mut app,
        N,
        N,
        Vec3::new(0.0, 2.4, 3.0),
        Vec3::new(0.0, -0.6, 0.0),
        TextureFormat::Rgba8UnormSrgb,
    );
    let shot = capture(&mut app, &image, 8);
    let name = format!("plugin_receive_{light:?}_{caster:?}{}", if receives { "" } else { "_not_receiver" });
    save(&shot, &format!("{}/{name}.png", env!("CARGO_TARGET_TMPDIR")));
    shot
}

/// Mean |Δ| (of 255, over RGB) between the SDF box's pixels (right half,
/// neither the red spheres nor the clear colour) and their mirror images on
/// the mesh box, and how many pairs.
fn box_mirror_difference(shot: &Image) -> (f64, usize) {
    let n = shot.width();
    let red = |p: [u8; 4]| p[0] > 150 && p[1] < 60 && p[2] < 60;
    let blue = |p: [u8; 4]| p[2] > 200 && p[0] < 40 && p[1] < 40;
    let (mut total, mut count) = (0.0, 0);
    for y in 0..shot.height() {
        for x in n / 2..n {
            let (a, b) = (pixel(shot, x, y), pixel(shot, n - 1 - x, y));
            if red(a) || red(b) || blue(a) || blue(b) {
                continue;
            }
            total += (0..3).map(|c| (a[c] as f64 - b[c] as f64).abs()).sum::<f64>() / 3.0;
            count += 1;
        }
    }
    (total / count.max(1) as f64, count)
}

#[test]
fn sdf_objects_receive_shadows_from_meshes_and_from_each_other() {
    for light in [ShadowLight::Directional, ShadowLight::Point, ShadowLight::Spot] {
        for caster in [Caster::Mesh, Caster::Sdf] {
            let (mean, pairs) = box_mirror_difference(&receiving_scene(light, caster, true));
            println!(
                "{light:?} light, {caster:?} caster: SDF box vs mesh box, {pairs} pixel pairs, mean |Δ| {mean:.2}/255"
            );
            assert!(pairs > 3000, "both boxes must fill the view ({pairs} pairs)");
            assert!(
                mean <= 2.0,
                "{light:?}, {caster:?} caster: the SDF box is shadowed unlike the mesh box ({mean:.2}/255)"
            );
        }
        // The control: an SDF box that receives no shadow fails the check.
        let (mean, _) = box_mirror_difference(&receiving_scene(light, Caster::Mesh, false));
        println!("{light:?} light, the SDF box a NotShadowReceiver: mean |Δ| {mean:.2}/255");
        assert!(mean > 2.0, "without receiving, the check must fail ({mean:.2}/255)");
    }
}

/// An SDF sphere (x > 0) and a mesh sphere (x < 0) resting on a mesh floor,
/// lit by ambient light only, seen by a camera with a depth and normal
/// prepass and SSAO: the floor darkens where each sphere meets it.
fn ssao_scene(settings: NlstSettings) -> Image {
    use bevy::core_pipeline::prepass::{DepthPrepass, NormalPrepass};
    use bevy::pbr::ScreenSpaceAmbientOcclusion;
    const N: u32 = 128;
    let mut app = headless_app();
    app.world_mut().insert_resource(settings);
    app.world_mut().insert_resource(GlobalAmbientLight { brightness: 1_500.0, ..default() });
    // A little light from above, so the spheres show their shape.
    app.world_mut().spawn((
        DirectionalLight { illuminance: 600.0, ..default() },
        Transform::from_xyz(0.0, 4.0, 1.0).looking_at(Vec3::ZERO, Vec3::Y),
    ));
    let grey = Color::srgb(0.7, 0.7, 0.7);
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.6)).unwrap());
    app.world_mut().spawn((
        SdfShape(sdf),
        SdfMaterial { base_color: grey, perceptual_roughness: 1.0, ..default() },
        Transform::from_xyz(1.0, 0.0, 0.0),
    ));
    let material = app.world_mut().resource_mut::<Assets<StandardMaterial>>().add(StandardMaterial {
        base_color: grey,
        perceptual_roughness: 1.0,
        ..default()
    });
    let mut meshes = app.world_mut().resource_mut::<Assets<Mesh>>();
    let ball = meshes.add(Sphere::new(0.6).mesh().uv(128, 64));
    let floor = meshes.add(Plane3d::default().mesh().size(10.0, 10.0));
    app.world_mut().spawn((Mesh3d(ball), MeshMaterial3d(material.clone()), Transform::from_xyz(-1.0, 0.0, 0.0)));
    app.world_mut().spawn((Mesh3d(floor), MeshMaterial3d(material), Transform::from_xyz(0.0, -0.6, 0.0)));
    let (camera, image) = spawn_camera(
        &mut app,
        N,
        N,
        Vec3::new(0.0, 1.5, 3.2),
        Vec3::new(0.0, -0.4, 0.0),
        TextureFormat::Rgba8UnormSrgb,
    );
    app.world_mut().entity_mut(camera).insert((DepthPrepass, NormalPrepass, ScreenSpaceAmbientOcclusion::default()));
    let shot = capture(&mut app, &image, 8);
    let name = if settings_writes(&app) { "plugin_prepass_ssao" } else { "plugin_prepass_ssao_not_written" };
    save(&shot, &format!("{}/{name}.png", env!("CARGO_TARGET_TMPDIR")));
    shot
}

fn settings_writes(app: &App) -> bool {
    app.world().resource::<NlstSettings>().write_prepasses
}

/// Over the band where the spheres meet the floor (the rows from the image's
/// centre to three quarters down): the mean brightness of 0..=255 of the SDF
/// half's pixels and of the mesh half's, and the mean |Δ| between mirrored pixels.
fn contact_occlusion(shot: &Image) -> (f64, f64, f64) {
    let n = shot.width();
    let (mut sdf, mut mesh, mut diff, mut count) = (0.0, 0.0, 0.0, 0);
    let bright = |p: [u8; 4]| (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0;
    for y in shot.height() / 2..shot.height() * 3 / 4 {
        for x in n / 2..n {
            let (a, b) = (pixel(shot, x, y), pixel(shot, n - 1 - x, y));
            sdf += bright(a);
            mesh += bright(b);
            diff += (0..3).map(|c| (a[c] as f64 - b[c] as f64).abs()).sum::<f64>() / 3.0;
            count += 1;
        }
    }
    let c = count.max(1) as f64;
    (sdf / c, mesh / c, diff / c)
}

#[test]
fn ssao_with_a_depth_and_normal_prepass_sees_sdf_objects() {
    let (sdf, mesh, diff) = contact_occlusion(&ssao_scene(NlstSettings::default()));
    println!(
        "prepass written: contact band brightness SDF side {sdf:.1}, mesh side {mesh:.1}; mirrored mean |Δ| {diff:.2}/255"
    );
    let (sdf_off, mesh_off, diff_off) =
        contact_occlusion(&ssao_scene(NlstSettings { write_prepasses: false, ..default() }));
    println!(
        "control, prepass not written: SDF side {sdf_off:.1}, mesh side {mesh_off:.1}; mirrored mean |Δ| {diff_off:.2}/255"
    );
    assert!(diff <= 2.0, "SSAO darkens the floor by the SDF sphere unlike by the mesh sphere ({diff:.2}/255)");
    // The control: SSAO that does not see the SDF leaves its floor brighter,
    // so the check can fail.
    assert!(diff_off > 2.0 && sdf_off > mesh_off, "without the prepass the check must fail ({diff_off:.2}/255)");
}

/// Per pixel of an `n × n` perspective camera (Bevy's default vertical
/// field of view, π/4) at `eye` looking at the origin: the fraction of a 4×4
/// grid of rays in the pixel that meet the sphere of `radius` at `centre`
/// (16× supersampled, by the ray/sphere distance: independent of any tracer).
fn sphere_coverage(n: u32, eye: Vec3, centre: Vec3, radius: f32) -> Vec<f32> {
    let grid: Vec<Vec2> = (0..16).map(|k| Vec2::new((k % 4) as f32 + 0.5, (k / 4) as f32 + 0.5) / 4.0).collect();
    sphere_coverage_at(n, eye, centre, radius, &grid)
}

/// As [`sphere_coverage`], the fraction of rays at `samples` (positions in
/// the pixel, 0..1, y down) that meet the sphere.
fn sphere_coverage_at(n: u32, eye: Vec3, centre: Vec3, radius: f32, samples: &[Vec2]) -> Vec<f32> {
    let forward = (-eye).normalize();
    let right = forward.cross(Vec3::Y).normalize();
    let up = right.cross(forward);
    let tan = (std::f32::consts::FRAC_PI_4 / 2.0).tan();
    let mut coverage = vec![0.0; (n * n) as usize];
    for y in 0..n {
        for x in 0..n {
            let mut inside = 0;
            for s in samples {
                let u = (x as f32 + s.x) / n as f32 * 2.0 - 1.0;
                let v = 1.0 - (y as f32 + s.y) / n as f32 * 2.0;
                let d = (forward + right * u * tan + up * v * tan).normalize();
                let to_centre = centre - eye;
                let along = to_centre.dot(d);
                if along > 0.0 && (to_centre - d * along).length() < radius {
                    inside += 1;
                }
            }
            coverage[(y * n + x) as usize] = inside as f32 / samples.len() as f32;
        }
    }
    coverage
}

/// An unlit white SDF sphere on black with `msaa`: each pixel's coverage
/// (its linear value), and the mean |Δ| against the 16× supersampled
/// coverage over the silhouette pixels (those partly covered), how many, and
/// the mean |Δ| of exact coverage at the four standard sample positions (the
/// best 4× MSAA can do).
fn sphere_coverage_error(msaa: Msaa) -> (f64, usize, f64) {
    const N: u32 = 96;
    let (eye, radius) = (Vec3::new(0.0, 0.0, 4.0), 0.9);
    let mut app = headless_app();
    let sphere = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(radius as f64)).unwrap());
    app.world_mut().spawn((SdfShape(sphere), unlit_sdf(Color::WHITE)));
    let (camera, image) = spawn_camera(&mut app, N, N, eye, Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    app.world_mut()
        .entity_mut(camera)
        .insert((msaa, Camera { clear_color: ClearColorConfig::Custom(Color::BLACK), ..default() }));
    let shot = capture(&mut app, &image, 2);
    save(&shot, &format!("{}/plugin_msaa_{msaa:?}.png", env!("CARGO_TARGET_TMPDIR")));
    let reference = sphere_coverage(N, eye, Vec3::ZERO, radius);
    let standard = [Vec2::new(0.375, 0.125), Vec2::new(0.875, 0.375), Vec2::new(0.125, 0.625), Vec2::new(0.625, 0.875)];
    let best = sphere_coverage_at(N, eye, Vec3::ZERO, radius, &standard);
    let (mut total, mut count, mut floor) = (0.0, 0, 0.0);
    for y in 0..N {
        for x in 0..N {
            let truth = reference[(y * N + x) as usize];
            if truth == 0.0 || truth == 1.0 {
                continue;
            }
            let drawn = Color::srgb_u8(pixel(&shot, x, y)[0], 0, 0).to_linear().red;
            total += (drawn - truth).abs() as f64;
            floor += (best[(y * N + x) as usize] - truth).abs() as f64;
            count += 1;
        }
    }
    let c = count.max(1) as f64;
    (total / c, count, floor / c)
}

#[test]
fn msaa_antialiases_sdf_silhouettes_like_a_supersampled_reference() {
    let (error, pixels, best) = sphere_coverage_error(Msaa::Sample4);
    let (aliased, ..) = sphere_coverage_error(Msaa::Off);
    println!(
        "MSAA 4x: coverage error on {pixels} silhouette pixels against 16x supersampling: mean {error:.3} \
         (exact coverage at the 4 standard samples: {best:.3}; without MSAA: {aliased:.3})"
    );
    assert!(pixels > 100, "the sphere's silhouette must be on screen ({pixels} pixels)");
    assert!(error <= 0.1, "silhouette coverage is off by {error:.3} on average");
    // The control: one sample per pixel is off by far more.
    assert!(aliased > 0.15, "without MSAA the check must fail ({aliased:.3})");
}

/// Components added to a test camera.
type CameraSetup = dyn Fn(&mut EntityWorldMut);

#[test]
fn fxaa_smaa_and_taa_treat_sdf_objects_as_meshes() {
    use bevy::anti_alias::{fxaa::Fxaa, smaa::Smaa, taa::TemporalAntiAliasing};
    let plain = lit_scene(500.0, Look::PLAIN);
    let methods: [(&str, &CameraSetup); 3] = [
        ("_fxaa", &|c| {
            c.insert(Fxaa::default());
        }),
        ("_smaa", &|c| {
            c.insert(Smaa::default());
        }),
        ("_taa", &|c| {
            c.insert(TemporalAntiAliasing::default());
        }),
    ];
    for (label, configure) in methods {
        let shot = lit_scene_configured(500.0, Look::PLAIN, None, label, configure);
        let (mean, worst, count) = mirror_difference(&shot, &shot);
        // The filter changed the SDF sphere's silhouette as it changed the mesh's.
        let changed = |x_range: std::ops::Range<u32>| {
            (0..shot.height())
                .flat_map(|y| x_range.clone().map(move |x| (x, y)))
                .filter(|&(x, y)| pixel(&shot, x, y) != pixel(&plain, x, y))
                .count()
        };
        let n = shot.width();
        let (sdf_changed, mesh_changed) = (changed(n / 2..n), changed(0..n / 2));
        println!(
            "{label}: SDF vs mesh sphere mean |Δ| {mean:.2}/255 (worst {worst:.0}) over {count} pairs; pixels the \
             filter changed: SDF side {sdf_changed}, mesh side {mesh_changed}"
        );
        assert!(count > 800, "{label}: both spheres must be on screen ({count} pairs)");
        assert!(mean <= 2.0, "{label}: the SDF sphere is filtered unlike the mesh ({mean:.2}/255)");
        assert!(
            sdf_changed as f64 >= 0.5 * mesh_changed as f64 && mesh_changed > 20,
            "{label}: the filter must act on the SDF sphere as on the mesh ({sdf_changed} vs {mesh_changed} pixels)"
        );
    }
}

#[test]
fn motion_vector_prepass_follows_rigid_and_deformation_motion() {
    // The grabbed-sphere scene's sphere with a KelvinletEffector child, and a
    // camera with depth and motion-vector prepasses. Every frame flips
    // between two states: the brush at rest with the sphere at the origin,
    // and the brush grabbed with the sphere moved a little. The motion
    // vectors of each frame must be where each traced point is now less
    // where the same material point was a frame ago, both placed and
    // projected by the camera: the CPU's NLST gives each pixel's rest point,
    // the CPU's stacks of the two states where it went. The control: the
    // rigid motion alone, which misses the grab, must fail the check. Then
    // the state is held: from the first still frame on, no motion at all.
    use bevy::core_pipeline::prepass::{DepthPrepass, MotionVectorPrepass};
    use nlst::deform::{DeformStack, Deformation};
    let n = EFFECTOR_VIEW;
    let mut buffer = None;
    let mut s = grabbed_sphere_app_with(|app| {
        buffer = Some(prepass_readback::add(app, n, prepass_readback::Read::MotionVectors))
    });
    let buffer = buffer.unwrap();
    let camera = {
        let mut q = s.app.world_mut().query_filtered::<Entity, With<Camera3d>>();
        q.single(s.app.world()).unwrap()
    };
    s.app.world_mut().entity_mut(camera).insert((DepthPrepass, MotionVectorPrepass));
    let frames = prepass_readback::collect(&mut s.app, buffer);
    let effector = (s.effector(), Transform::from_translation(s.center), DeformerOf(s.shape), ChildOf(s.shape));
    let brush = s.app.world_mut().spawn(effector).id();
    // The two states: (the brush's local position, the sphere's translation).
    let states = [(s.center, Vec3::ZERO), (s.center + s.displacement, Vec3::new(0.06, -0.03, 0.02))];
    let mut stacks = [DeformStack::default(), DeformStack::default()];
    // Flipping for 24 frames, then held.
    const FLIPPED: u32 = 24;
    let state_of = |tag: u32| if tag < FLIPPED { tag as usize % 2 } else { 1 };
    for tag in 0..FLIPPED + 6 {
        let (at, offset) = states[state_of(tag)];
        s.app.world_mut().entity_mut(brush).insert(Transform::from_translation(at));
        s.app.world_mut().entity_mut(s.shape).insert(Transform::from_translation(offset));
        s.app.world_mut().resource_mut::<prepass_readback::FrameTag>().0 = tag;
        s.app.update();
        let layer = s.app.world().get::<SdfDeformer>(brush).unwrap();
        stacks[state_of(tag)] = DeformStack::new(vec![layer.deformer.clone()]);
    }
    let world = s.app.world_mut();
    let mut q = world.query::<(&Camera, &GlobalTransform)>();
    let (cam, cam_at) = q.single(world).unwrap();
    let clip_from_world = cam.clip_from_view() * cam_at.to_matrix().inverse();
    let frames = frames.lock().unwrap();
    // The last flipped frame of each state, and the first still one.
    let flipped = |state: usize| {
        frames.iter().filter(|(tag, _)| (12..FLIPPED).contains(tag) && state_of(*tag) == state).max_by_key(|(t, _)| *t)
    };
    let still = frames.iter().filter(|(tag, _)| *tag >= FLIPPED).min_by_key(|(t, _)| *t);
    let project = |p: DVec3| {
        let c = clip_from_world * p.as_vec3().extend(1.0);
        Vec2::new(c.x, c.y) / c.w
    };
    for (label, frame) in [("flipped", flipped(0)), ("flipped", flipped(1)), ("still", still)] {
        let Some((tag, motion)) = frame else { panic!("no {label} motion vectors read back") };
        let (now, before) = (state_of(*tag), state_of(tag - 1));
        let (offset_now, offset_before) = (states[now].1.as_dvec3(), states[before].1.as_dvec3());
        // The CPU's NLST of this state: the sphere's space is the world less its offset.
        let mut scene = s.scene.clone();
        scene.deformations = stacks[now].clone();
        scene.camera.eye -= offset_now;
        scene.camera.target -= offset_now;
        let frame = scene.prepare().unwrap().render(nlst::trace::Method::Nlst, n);
        let hit = |x: i64, y: i64| {
            (0..n as i64).contains(&x)
                && (0..n as i64).contains(&y)
                && frame.pixels[(y * n as i64 + x) as usize].outcome == nlst::trace::Outcome::Hit
        };
        let (mut inside, mut agree, mut rigid_agree, mut deforming) = (0, 0, 0, 0);
        let mut worst = 0.0f32;
        for y in 0..n as i64 {
            for x in 0..n as i64 {
                // Inside the silhouette (GPU and CPU masks may differ at its edge).
                if ![(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)].iter().all(|(dx, dy)| hit(x + dx, y + dy)) {
                    continue;
                }
                let rest = frame.pixels[(y * n as i64 + x) as usize].rest;
                let world_now = stacks[now].apply(rest) + offset_now;
                let world_before = stacks[before].apply(rest) + offset_before;
                let uv = |a: Vec2, b: Vec2| (a - b) * Vec2::new(0.5, -0.5);
                let expected = uv(project(world_now), project(world_before));
                let rigid = uv(project(world_now), project(world_now - offset_now + offset_before));
                let got = Vec2::from(motion[(y * n as i64 + x) as usize]);
                // A tenth of a pixel.
                let tolerance = 0.1 / n as f32;
                inside += 1;
                agree += ((got - expected).length() <= tolerance) as usize;
                rigid_agree += ((rigid - expected).length() <= tolerance) as usize;
                deforming += ((rigid - expected).length() > 4.0 * tolerance) as usize;
                worst = worst.max((got - expected).length() * n as f32);
            }
        }
        let pct = |k: usize| 100.0 * k as f64 / inside.max(1) as f64;
        println!(
            "motion vectors, {label} frame {tag} (state {now}): within 0.1 px of the expected motion on {:.2}% of {inside} inner pixels (worst {worst:.3} px); the rigid motion alone on {:.2}%; the deformation moves {deforming} pixels by more than 0.4 px",
            pct(agree),
            pct(rigid_agree)
        );
        assert!(inside > 300, "the sphere must cover the view ({inside} pixels)");
        assert!(pct(agree) >= 99.0, "{label}: motion vectors agree on only {:.2}%", pct(agree));
        if label == "flipped" {
            assert!(deforming > 100, "the grab must move the surface ({deforming} pixels)");
            assert!(
                pct(rigid_agree) < 90.0,
                "the control must fail: the rigid motion agrees on {:.2}%",
                pct(rigid_agree)
            );
        }
    }
}

/// A pointer grid for the picking test: (pointer, pixel position).
#[derive(Resource, Default)]
struct PickGrid(Vec<(bevy::picking::pointer::PointerId, Vec2)>);

/// The SDF backend's hits of the last frame, per pointer: (entity, depth).
#[derive(Resource, Default)]
struct PickHits(std::collections::HashMap<bevy::picking::pointer::PointerId, (Entity, f32)>);

/// Each grid pointer's ray from the camera into bevy_picking's `RayMap`, as
/// a window's pointer would give it (a headless app has no window).
fn grid_rays(
    grid: Res<PickGrid>,
    cameras: Query<(Entity, &Camera, &GlobalTransform)>,
    mut rays: ResMut<bevy::picking::backend::ray::RayMap>,
) {
    for (camera_entity, camera, at) in &cameras {
        for &(pointer, position) in &grid.0 {
            if let Ok(ray) = camera.viewport_to_world(at, position) {
                rays.map.insert(bevy::picking::backend::ray::RayId::new(camera_entity, pointer), ray);
            }
        }
    }
}

/// This frame's hits only.
fn collect_hits(mut reader: MessageReader<bevy::picking::backend::PointerHits>, mut hits: ResMut<PickHits>) {
    hits.0.clear();
    for message in reader.read() {
        for (entity, data) in &message.picks {
            hits.0.insert(message.pointer, (*entity, data.depth));
        }
    }
}

#[test]
fn picking_hits_sdf_objects_where_the_gpu_image_shows_them() {
    // The grabbed-sphere scene's sphere, turned and moved, grabbed by an
    // effector, seen by a camera with a depth prepass; a pointer at the
    // centre of every second pixel. Each pointer's ray goes through
    // bevy_picking (its RayMap, then the SDF backend, then the hover map).
    // Where the GPU image shows the object, the backend's hit distance must
    // be the distance to the image's depth at that pixel within 1e-3 of the
    // object's size; where it shows background, no hit; every hit pointer
    // hovers the object, and `Pointer<Over>` reaches it.
    use bevy::picking::PickingSystems;
    use bevy::picking::pointer::{Location, PointerId, PointerLocation};
    let n = EFFECTOR_VIEW;
    let mut buffer = None;
    let mut s = grabbed_sphere_app_with(|app| {
        buffer = Some(prepass_readback::add(app, n, prepass_readback::Read::Depth));
        app.add_plugins(NlstPickingPlugin).init_resource::<PickGrid>().init_resource::<PickHits>().add_systems(
            PreUpdate,
            (
                grid_rays.after(PickingSystems::ProcessInput).before(PickingSystems::Backend),
                collect_hits.after(PickingSystems::Backend),
            ),
        );
    });
    let camera = {
        let mut q = s.app.world_mut().query_filtered::<Entity, With<Camera3d>>();
        q.single(s.app.world()).unwrap()
    };
    s.app.world_mut().entity_mut(camera).insert(bevy::core_pipeline::prepass::DepthPrepass);
    let frames = prepass_readback::collect(&mut s.app, buffer.unwrap());
    let placed = Transform::from_xyz(0.1, -0.05, 0.0).with_rotation(Quat::from_rotation_z(0.3));
    s.app.world_mut().entity_mut(s.shape).insert(placed);
    let effector = (s.effector(), Transform::from_translation(s.center), DeformerOf(s.shape), ChildOf(s.shape));
    let brush = s.app.world_mut().spawn(effector).id();
    let overs = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let counter = overs.clone();
    s.app.world_mut().entity_mut(s.shape).observe(move |_: On<Pointer<Over>>| {
        counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    });
    for _ in 0..3 {
        s.app.update();
    }
    s.app.world_mut().entity_mut(brush).insert(Transform::from_translation(s.center + s.displacement));
    let target = bevy::camera::NormalizedRenderTarget::Image(s.image.clone().into());
    let mut grid = Vec::new();
    for k in 0..(n / 2) * (n / 2) {
        let position = Vec2::new((2 * (k % (n / 2))) as f32 + 0.5, (2 * (k / (n / 2))) as f32 + 0.5);
        let pointer = PointerId::Custom(bevy::asset::uuid::Uuid::from_u128(k as u128 + 1));
        s.app.world_mut().spawn((pointer, PointerLocation::new(Location { target: target.clone(), position })));
        grid.push((pointer, position));
    }
    s.app.world_mut().resource_mut::<PickGrid>().0 = grid.clone();
    for _ in 0..8 {
        s.app.update();
    }
    let world = s.app.world_mut();
    let mut q = world.query::<(&Camera, &GlobalTransform)>();
    let (cam, cam_at) = q.single(world).unwrap();
    let (cam, cam_at) = (cam.clone(), *cam_at);
    let world_from_clip = (cam.clip_from_view() * cam_at.to_matrix().inverse()).inverse();
    let size = s.scene.prepare().unwrap().object_size() as f32;
    let frames = frames.lock().unwrap();
    let (_, depth) = frames.last().expect("the prepass depth read back");
    let hits = &s.app.world().resource::<PickHits>().0;
    let hover = s.app.world().resource::<bevy::picking::hover::HoverMap>();
    let (mut shown, mut agree, mut background, mut background_hits, mut missed, mut hovered) = (0, 0, 0, 0, 0, 0);
    let mut worst = 0.0f32;
    for (pointer, position) in &grid {
        let (x, y) = (position.x as u32, position.y as u32);
        let d = depth[(y * n + x) as usize][0];
        let hit = hits.get(pointer);
        if d == 0.0 {
            background += 1;
            background_hits += hit.is_some() as usize;
            continue;
        }
        shown += 1;
        let ndc = Vec2::new(position.x / n as f32 * 2.0 - 1.0, 1.0 - position.y / n as f32 * 2.0);
        let p = world_from_clip * ndc.extend(d).extend(1.0);
        let gpu_point = p.truncate() / p.w;
        let ray = cam.viewport_to_world(&cam_at, *position).unwrap();
        let gpu_distance = (gpu_point - ray.origin).length();
        let Some(&(entity, distance)) = hit else {
            missed += 1;
            continue;
        };
        assert_eq!(entity, s.shape);
        let off = (distance - gpu_distance).abs();
        worst = worst.max(off / size);
        agree += (off <= 1e-3 * size) as usize;
        hovered += hover.get(pointer).is_some_and(|h| h.contains_key(&s.shape)) as usize;
    }
    let overs = overs.load(std::sync::atomic::Ordering::Relaxed);
    println!(
        "picking: {shown} pointers over the object: {agree} hits within 1e-3 of the size of the GPU depth (worst {worst:.2e} of the size), {missed} missed; {background} over background: {background_hits} hit; {hovered} hover the object, {overs} Pointer<Over>"
    );
    assert!(shown > 150 && background > 150, "the grid must cover object and background ({shown}, {background})");
    let pct = 100.0 * agree as f64 / shown as f64;
    assert!(pct >= 99.0, "hit distances agree with the GPU depth on only {pct:.2}%");
    // Silhouette pixels where the CPU's and the GPU's masks differ (parity: ≤ 0.2%).
    assert!(
        missed * 100 <= shown && background_hits * 100 <= background,
        "{missed} missed, {background_hits} false hits"
    );
    assert_eq!(hovered, shown - missed, "every hit pointer hovers the object");
    assert!(overs >= hovered, "Pointer<Over> reached the object {overs} times for {hovered} hovering pointers");
}

#[test]
fn sdf_ray_casts_and_contains_agree_on_the_deformed_shape() {
    // Two independent answers for a turned, scaled, grabbed sphere: the ray
    // cast (the core's NLST) from each end of a segment through it gives
    // where the segment enters and leaves the surface; `contains` (Newton
    // inversion of the deformation, then the rest SDF's sign) must say
    // inside for points between them and outside beyond, on many segments.
    // The control: the rest shape's sign (no inversion) gets many wrong.
    let mut s = grabbed_sphere_app();
    let placed = Transform::from_xyz(0.2, 0.1, -0.1)
        .with_rotation(Quat::from_rotation_y(0.7))
        .with_scale(Vec3::new(1.2, 1.0, 0.9));
    s.app.world_mut().entity_mut(s.shape).insert(placed);
    let effector = (s.effector(), Transform::from_translation(s.center), DeformerOf(s.shape), ChildOf(s.shape));
    let brush = s.app.world_mut().spawn(effector).id();
    for _ in 0..2 {
        s.app.update();
    }
    s.app.world_mut().entity_mut(brush).insert(Transform::from_translation(s.center + s.displacement));
    for _ in 0..2 {
        s.app.update();
    }
    let shape = s.shape;
    let rest_sdf = Sdf::new(s.scene.shape.clone()).unwrap();
    let size = rest_sdf.program().size() as f32;
    let centre = placed.transform_point(s.center + 0.5 * s.displacement);
    let mut state: bevy::ecs::system::SystemState<SdfRayCast> = bevy::ecs::system::SystemState::new(s.app.world_mut());
    let mut cast = state.get_mut(s.app.world_mut()).unwrap();
    let (mut segments, mut points, mut agree, mut rest_agree) = (0, 0, 0, 0);
    let mut rng = 12345u64;
    let mut next = || {
        rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (rng >> 33) as f32 / (1u64 << 31) as f32 * 2.0 - 1.0
    };
    for _ in 0..60 {
        let dir = Vec3::new(next(), next(), next()).normalize_or(Vec3::X);
        let through = centre + 0.3 * Vec3::new(next(), next(), next());
        let (a, b) = (through - 3.0 * dir, through + 3.0 * dir);
        let settings = SdfRayCastSettings { angular_tolerance: 1e-4, ..default() };
        let forward = cast.cast_ray(Ray3d::new(a, Dir3::new(b - a).unwrap()), &settings);
        let back = cast.cast_ray(Ray3d::new(b, Dir3::new(a - b).unwrap()), &settings);
        let (Some((e1, enter)), Some((e2, leave))) = (forward, back) else { continue };
        assert!(e1 == shape && e2 == shape);
        let (t_in, t_out) = (enter.distance, (b - a).length() - leave.distance);
        if t_out - t_in < 0.1 * size {
            continue;
        }
        segments += 1;
        // Hits lie on the surface; normals are unit and face the ray's origin side.
        assert!((enter.normal.length() - 1.0).abs() < 1e-3 && enter.normal.dot(b - a) < 0.0, "{enter:?}");
        let margin = 2e-3 * size;
        for k in 0..40 {
            let t = (k as f32 + 0.5) / 40.0 * (b - a).length();
            if (t - t_in).abs() < margin || (t - t_out).abs() < margin {
                continue;
            }
            let p = a + dir * t;
            let expected = t > t_in && t < t_out;
            points += 1;
            agree += (cast.contains(shape, p) == expected) as usize;
            let rest_inside =
                rest_sdf.program().distance(placed.compute_affine().inverse().transform_point3(p).as_dvec3()) < 0.0;
            rest_agree += (rest_inside == expected) as usize;
        }
    }
    let pct = |k: usize| 100.0 * k as f64 / points.max(1) as f64;
    println!(
        "contains: {segments} segments, {points} points: agrees with the ray casts' entry and exit on {:.2}%; the rest shape's sign on {:.2}%",
        pct(agree),
        pct(rest_agree)
    );
    assert!(segments >= 40 && points > 1000, "{segments} segments, {points} points");
    assert!(pct(agree) >= 99.5, "contains agrees on only {:.2}%", pct(agree));
    assert!(pct(rest_agree) < 97.0, "the control must fail: the rest shape agrees on {:.2}%", pct(rest_agree));
    // Not an SDF object, or a point far away: not inside.
    assert!(!cast.contains(brush, centre) && !cast.contains(shape, Vec3::splat(1e6)));
}

#[test]
fn twist_and_bend_effector_entities_warp_their_shape_where_the_cpu_says() {
    // The twisted-bar and bend-past-half-turn scenes' shapes, each bent by a
    // TwistEffector / BendEffector entity, a child of the shape, placed and
    // turned off the axes: the layer it writes is the warp with the entity's
    // origin and axes, and the GPU image matches the CPU's NLST of the scene
    // with that warp; the plain shape's image (the control) does not.
    let n = 64;
    let turned = Transform::from_xyz(0.1, 0.15, -0.05).with_rotation(Quat::from_euler(EulerRot::XYZ, 0.2, 0.4, 0.3));
    for (name, twist) in [("twisted_bar", true), ("stability/bend_past_half_turn", false)] {
        let mut scene = load_scene(name);
        scene.camera.fov_y_degrees = 45.0;
        let mut app = headless_app();
        let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(scene.shape.clone()).unwrap());
        let shape = app.world_mut().spawn((SdfShape(sdf), unlit_sdf(Color::srgb(0.0, 1.0, 0.0)))).id();
        let (x, y) = (turned.rotation * Vec3::X, turned.rotation * Vec3::Y);
        let warp = match (twist, &scene.deformations.layers[0]) {
            (true, Deformer::Twist(t)) => {
                let rate = t.rate as f32;
                app.world_mut().spawn((TwistEffector { rate }, turned, DeformerOf(shape), ChildOf(shape)));
                Deformer::Twist(TwistWarp { origin: turned.translation.as_dvec3(), axis: y.as_dvec3(), rate: t.rate })
            }
            (false, Deformer::Bend(b)) => {
                let region =
                    b.region.map(|r| BendSpan { start: r.start as f32, end: r.end as f32, ramp: r.ramp as f32 });
                let effector = BendEffector { curvature: b.curvature as f32, region };
                app.world_mut().spawn((effector, turned, DeformerOf(shape), ChildOf(shape)));
                Deformer::Bend(BendWarp {
                    origin: turned.translation.as_dvec3(),
                    axis: y.as_dvec3(),
                    toward: x.as_dvec3(),
                    curvature: b.curvature as f32 as f64,
                    region: b.region.map(|r| BendRegion {
                        start: r.start as f32 as f64,
                        end: r.end as f32 as f64,
                        ramp: r.ramp as f32 as f64,
                    }),
                })
            }
            _ => panic!("{name}: a twist or a bend scene"),
        };
        let c = &scene.camera;
        let (_, image) =
            spawn_camera(&mut app, n, n, c.eye.as_vec3(), c.target.as_vec3(), TextureFormat::Rgba8UnormSrgb);
        let shot = capture(&mut app, &image, 3);
        save(
            &shot,
            &format!("{}/plugin_{}_effector.png", env!("CARGO_TARGET_TMPDIR"), if twist { "twist" } else { "bend" }),
        );
        // The layer the entity wrote: the warp of its frame.
        let mut layers = app.world_mut().query::<&SdfDeformer>();
        let written = layers.single(app.world()).unwrap().deformer.clone();
        let (a, b) = (format!("{written:?}"), format!("{warp:?}"));
        let close = match (&written, &warp) {
            (Deformer::Twist(w), Deformer::Twist(e)) => {
                (w.origin - e.origin).length() < 1e-6 && (w.axis - e.axis).length() < 1e-6 && w.rate == e.rate
            }
            (Deformer::Bend(w), Deformer::Bend(e)) => {
                (w.origin - e.origin).length() < 1e-6
                    && (w.axis - e.axis).length() < 1e-6
                    && (w.toward - e.toward).length() < 1e-6
                    && w.curvature == e.curvature
                    && w.region == e.region
            }
            _ => false,
        };
        assert!(close, "{name}: wrote {a}, expected {b}");
        let mut expected = scene.clone();
        expected.deformations = nlst::deform::DeformStack::new(vec![written]);
        let warped = cpu_hit_mask(&expected, scene.camera.clone(), n);
        let mut plain = scene.clone();
        plain.deformations = nlst::deform::DeformStack::default();
        let plain = cpu_hit_mask(&plain, scene.camera.clone(), n);
        let wrong = mask_differences(&shot, UVec2::ZERO, n, &warped);
        let control = mask_differences(&shot, UVec2::ZERO, n, &plain);
        let shown = warped.iter().filter(|&&h| h).count();
        println!(
            "{name}: the effector's warp: {wrong} of {} pixels off the CPU ({shown} show it); the plain shape's mask: {control}",
            n * n
        );
        assert!(shown > 300, "{name}: the shape must be on screen ({shown} pixels)");
        assert!(wrong * 200 <= (n * n) as usize, "{name}: {wrong} pixels off the CPU");
        assert!(control > 20 * wrong.max(1), "{name}: the control must fail ({control} pixels off the plain shape)");
    }
}

#[test]
fn the_effector_systems_time_counts_in_the_plugin_cpu() {
    // A bar with a Kelvinlet effector, a twist effector and a 3×3×3 lattice
    // cage as entities, each moved every frame: each effector system's time
    // is taken, and the plugin's CPU time counts their sum.
    let mut app = headless_app();
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.3)).unwrap());
    let shape = app.world_mut().spawn(SdfShape(sdf)).id();
    let grab = app
        .world_mut()
        .spawn((KelvinletEffector::default(), Transform::default(), DeformerOf(shape), ChildOf(shape)))
        .id();
    let twist = app.world_mut().spawn((TwistEffector { rate: 0.5 }, DeformerOf(shape), ChildOf(shape))).id();
    let cage = LatticeCage { min: Vec3::splat(-0.4), max: Vec3::splat(0.4), resolution: UVec3::splat(3) };
    let (_, points) = {
        let mut commands = app.world_mut().commands();
        let spawned = cage.spawn(&mut commands, shape);
        app.world_mut().flush();
        spawned
    };
    for frame in 1..=3 {
        let step = 0.02 * frame as f32;
        for (entity, at) in [(grab, Vec3::X * step), (twist, Vec3::Y * step), (points[26], Vec3::splat(0.4 + step))] {
            app.world_mut().entity_mut(entity).insert(Transform::from_translation(at));
        }
        app.update();
        let times = app.world().resource::<EffectorTimes>().clone();
        let d = app.world().resource::<NlstDiagnostics>().clone();
        assert!(times.kelvinlet > 0.0 && times.warp > 0.0 && times.lattice > 0.0, "frame {frame}: {times:?}");
        let sum = times.kelvinlet + times.warp + times.lattice;
        assert_eq!(d.effector_update_ms, sum, "frame {frame}: the diagnostics' effector time is the systems' sum");
        let parts = d.skin_update_ms + d.effector_update_ms + d.hull_update_ms + d.render_cpu_ms;
        assert!((d.cpu_ms() - parts).abs() < 1e-12 && d.cpu_ms() > sum, "frame {frame}: {d:?}");
    }
    let layers = app.world().get::<ShapeDeformers>(shape).map_or(0, ShapeDeformers::len);
    assert_eq!(layers, 3, "the shape's layers: the three effectors'");
}

/// The entities of the world-serialization round trip: a shape loaded from
/// a file, a twist layer, a grab effector (moved from its rest) and a bend
/// effector. Returns the shape.
fn spawn_authored_blob(app: &mut App) -> Entity {
    let shape: Handle<Sdf> = app.world().resource::<AssetServer>().load("shapes/blob.sdf.ron");
    let material = SdfMaterial { base_color: Color::srgb(0.2, 0.9, 0.4), unlit: true, ..default() };
    let blob = app.world_mut().spawn((SdfShape(shape), material, Transform::from_xyz(0.1, 0.0, 0.0))).id();
    let twist = TwistWarp { origin: DVec3::ZERO, axis: DVec3::X, rate: 0.8 };
    app.world_mut().spawn((SdfDeformer::new(Deformer::Twist(twist), 0), DeformerOf(blob)));
    let rest = Transform::from_xyz(0.0, 0.5, 0.0);
    let grab = KelvinletEffector { radius: 0.45, rest: Some(rest), ..default() };
    // Distinct orders: ties go by entity, which a loaded world need not keep.
    let layer =
        |order| SdfDeformer::new(Deformer::Twist(TwistWarp { origin: DVec3::ZERO, axis: DVec3::Y, rate: 0.0 }), order);
    app.world_mut().spawn((grab, layer(1), Transform::from_xyz(0.25, 0.8, 0.1), DeformerOf(blob), ChildOf(blob)));
    let bend = BendEffector { curvature: 0.6, region: Some(BendSpan { start: -0.3, end: 0.3, ramp: 0.2 }) };
    let turned = Transform::from_xyz(0.0, -0.2, 0.0).with_rotation(Quat::from_rotation_z(0.4));
    app.world_mut().spawn((bend, layer(2), turned, DeformerOf(blob), ChildOf(blob)));
    blob
}

/// Renders `app`'s SDF objects from the round trip's camera, once the blob's
/// file has loaded and its hull is built.
fn render_authored(app: &mut App, name: &str) -> Image {
    let n = 96;
    let (_, image) =
        spawn_camera(app, n, n, Vec3::new(0.0, 0.4, 3.2), Vec3::new(0.0, 0.1, 0.0), TextureFormat::Rgba8UnormSrgb);
    for _ in 0..100 {
        app.update();
        let mut hulls = app.world_mut().query::<&ComputedSdfHull>();
        if hulls.iter(app.world()).any(|h| h.triangle_count() > 0) {
            break;
        }
    }
    let shot = capture(app, &image, 4);
    save(&shot, &format!("{}/plugin_scene_{name}.png", env!("CARGO_TARGET_TMPDIR")));
    shot
}

#[test]
fn scene_round_trip_keeps_shapes_deformers_and_effectors() {
    // A world with a shape loaded from a file, a twist layer, a moved grab
    // effector and a turned bend effector is saved as a DynamicWorld in RON
    // (the authored components, with both sides of each relationship, as
    // Bevy writes a world without running the relationship hooks) and loaded
    // into a fresh app: the loaded world renders the same image. The control: the shape alone
    // (its layers not loaded) renders another.
    use bevy::world_serialization::serde::WorldDeserializer;
    use bevy::world_serialization::{DynamicWorld, DynamicWorldBuilder};
    use serde::de::DeserializeSeed;
    let mut original = headless_app();
    let blob = spawn_authored_blob(&mut original);
    let before = render_authored(&mut original, "saved");
    let mut entities = vec![blob];
    let mut layers = original.world_mut().query_filtered::<Entity, With<DeformerOf>>();
    entities.extend(layers.iter(original.world()));
    let text = {
        let world = original.world();
        let registry = world.resource::<AppTypeRegistry>().read();
        let saved: DynamicWorld = DynamicWorldBuilder::from_world(world, &registry)
            .deny_all_components()
            .allow_component::<SdfShape>()
            .allow_component::<SdfMaterial>()
            .allow_component::<DeformationHull>()
            .allow_component::<SdfDeformer>()
            .allow_component::<DeformerOf>()
            .allow_component::<ShapeDeformers>()
            .allow_component::<KelvinletEffector>()
            .allow_component::<TwistEffector>()
            .allow_component::<BendEffector>()
            .allow_component::<Transform>()
            .allow_component::<ChildOf>()
            .allow_component::<Children>()
            .extract_entities(entities.into_iter())
            .build();
        saved.serialize(&registry).expect("the world serializes")
    };
    std::fs::write(format!("{}/plugin_scene.ron", env!("CARGO_TARGET_TMPDIR")), &text).unwrap();
    for name in ["SdfShape", "SdfDeformer", "KelvinletEffector", "BendEffector", "blob.sdf.ron", "Twist"] {
        assert!(text.contains(name), "the saved world names {name}:\n{text}");
    }
    let load = |text: &str, keep_layers: bool| {
        let mut app = headless_app();
        let dynamic = {
            let world = app.world();
            let registry = world.resource::<AppTypeRegistry>().read();
            let mut server = world.resource::<AssetServer>().clone();
            let mut deserializer = ron::de::Deserializer::from_str(text).expect("RON");
            WorldDeserializer { type_registry: &registry, load_from_path: &mut server }
                .deserialize(&mut deserializer)
                .expect("the world deserializes")
        };
        let mut map = Default::default();
        dynamic.write_to_world(app.world_mut(), &mut map).expect("the world is written");
        if !keep_layers {
            let mut layers = app.world_mut().query_filtered::<Entity, With<DeformerOf>>();
            let layers: Vec<Entity> = layers.iter(app.world()).collect();
            for e in layers {
                app.world_mut().despawn(e);
            }
        }
        app
    };
    let mut loaded = load(&text, true);
    let after = render_authored(&mut loaded, "loaded");
    let mut bare = load(&text, false);
    let plain = render_authored(&mut bare, "bare");
    let differ = |a: &Image, b: &Image| {
        (0..a.height())
            .flat_map(|y| (0..a.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| pixel(a, x, y) != pixel(b, x, y))
            .count()
    };
    let shown = (0..before.height())
        .flat_map(|y| (0..before.width()).map(move |x| (x, y)))
        .filter(|&(x, y)| pixel(&before, x, y)[..3] != [0, 0, 255])
        .count();
    let (same, control) = (differ(&before, &after), differ(&before, &plain));
    println!(
        "scene round trip: {} bytes of RON; the loaded world's image differs from the saved one's on {same} of {} pixels ({shown} show the blob); the shape without its layers on {control}",
        text.len(),
        before.width() * before.height()
    );
    assert!(shown > 1000, "the blob must be on screen ({shown} pixels)");
    assert_eq!(same, 0, "the loaded world must render the same image");
    assert!(control > 100, "the control must fail: the bare shape differs on only {control} pixels");
}

#[test]
fn lattice_cage_point_entities_bend_their_shape_where_the_cpu_says() {
    // The ffd_box scene's box and lattice, the lattice a LatticeCage on a
    // moved shape, its moved control points entities placed at rest plus
    // the scene's offsets: the layer written is the scene's lattice, and the
    // GPU image matches the CPU's NLST of the scene; the points at rest
    // (the control) show the plain box. A cage of resolution 40 is refused
    // with its last layer kept, not allocated.
    let n = 64;
    let scene = load_scene("ffd_box");
    let Deformer::Lattice(lattice) = &scene.deformations.layers[0] else { panic!("a lattice scene") };
    let mut app = headless_app();
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(scene.shape.clone()).unwrap());
    let offset = Vec3::new(0.2, -0.1, 0.0);
    let material = unlit_sdf(Color::srgb(0.0, 1.0, 0.0));
    let shape = app.world_mut().spawn((SdfShape(sdf), material, Transform::from_translation(offset))).id();
    let cage = LatticeCage { min: lattice.min.as_vec3(), max: lattice.max.as_vec3(), resolution: lattice.resolution };
    let (cage_entity, points) = {
        let mut commands = app.world_mut().commands();
        let spawned = cage.spawn(&mut commands, shape);
        app.world_mut().flush();
        spawned
    };
    assert_eq!(points.len(), (lattice.resolution.x * lattice.resolution.y * lattice.resolution.z) as usize);
    let c = &scene.camera;
    let (eye, target) = (c.eye.as_vec3() + offset, c.target.as_vec3() + offset);
    let (_, image) = spawn_camera(&mut app, n, n, eye, target, TextureFormat::Rgba8UnormSrgb);
    let at_rest = capture(&mut app, &image, 3);
    for (k, d) in lattice.displacements.iter().enumerate() {
        let index = app.world().get::<LatticePoint>(points[k]).unwrap().0;
        assert_eq!(lattice.index(index), k);
        let moved = cage.rest_point(index) + d.as_vec3();
        app.world_mut().entity_mut(points[k]).insert(Transform::from_translation(moved));
    }
    let moved = capture(&mut app, &image, 3);
    save(&moved, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_lattice_cage.png"));
    let Deformer::Lattice(written) = &app.world().get::<SdfDeformer>(cage_entity).unwrap().deformer else {
        panic!("the cage writes a lattice")
    };
    let worst =
        written.displacements.iter().zip(&lattice.displacements).map(|(a, b)| (*a - *b).length()).fold(0.0, f64::max);
    // Equal to f32's precision (the cage's box and the points' poses are f32).
    let box_off = (written.min - lattice.min).length().max((written.max - lattice.max).length());
    assert!(box_off < 1e-6 && worst < 1e-6, "{written:?}");
    let bent = cpu_hit_mask(&scene, scene.camera.clone(), n);
    let mut plain = scene.clone();
    plain.deformations = nlst::deform::DeformStack::default();
    let plain = cpu_hit_mask(&plain, scene.camera.clone(), n);
    let (moved_wrong, rest_wrong) =
        (mask_differences(&moved, UVec2::ZERO, n, &bent), mask_differences(&at_rest, UVec2::ZERO, n, &plain));
    let control = mask_differences(&moved, UVec2::ZERO, n, &plain);
    println!(
        "lattice cage: moved points {moved_wrong} of {} pixels off the CPU's NLST of the scene, at rest {rest_wrong} off the plain box; the moved image {control} off the plain box",
        n * n
    );
    assert!(moved_wrong * 200 <= (n * n) as usize && rest_wrong * 200 <= (n * n) as usize);
    assert!(control > 20 * moved_wrong.max(1), "the control must fail ({control} pixels)");
    // Out of range: refused, the last lattice kept, nothing allocated.
    app.world_mut().get_mut::<LatticeCage>(cage_entity).unwrap().resolution = UVec3::splat(40);
    app.update();
    let kept = &app.world().get::<SdfDeformer>(cage_entity).unwrap().deformer;
    assert!(matches!(kept, Deformer::Lattice(l) if l.resolution == lattice.resolution), "{kept:?}");
}

/// The pixels of `shot` of colour `rgb` (within 40 per channel).
fn pixels_of(shot: &Image, rgb: [u8; 3]) -> Vec<UVec2> {
    (0..shot.height())
        .flat_map(|y| (0..shot.width()).map(move |x| UVec2::new(x, y)))
        .filter(|p| {
            let c = pixel(shot, p.x, p.y);
            (0..3).all(|i| (c[i] as i32 - rgb[i] as i32).abs() <= 40)
        })
        .collect()
}

#[test]
fn gizmos_draw_effectors_and_hulls_where_they_are() {
    // The grabbed-sphere scene's sphere grabbed by an effector entity, seen
    // with NlstGizmosPlugin. Effector gizmos (magenta): every such pixel lies
    // on the projection of the effector's radius sphere or of its motion
    // arrow. Hull gizmos (red): the wireframe's extent holds the traced
    // silhouette (the hull encloses the surface) and is not much larger.
    // Each kind switched off (the control) draws no pixel of its colour.
    let shoot = |effectors: bool, hulls: bool| {
        let mut s = grabbed_sphere_app_with(|app| {
            app.add_plugins(NlstGizmosPlugin);
        });
        *s.app.world_mut().resource_mut::<NlstGizmos>() = NlstGizmos {
            effectors,
            hulls,
            lattices: false,
            skins: false,
            bounds: false,
            hull_color: Color::srgb(1.0, 0.0, 0.0),
            effector_color: Color::srgb(1.0, 0.0, 1.0),
        };
        let mut effector = s.effector();
        effector.radius = 0.3;
        let brush = s
            .app
            .world_mut()
            .spawn((effector, Transform::from_translation(s.center), DeformerOf(s.shape), ChildOf(s.shape)))
            .id();
        for _ in 0..2 {
            s.app.update();
        }
        s.app.world_mut().entity_mut(brush).insert(Transform::from_translation(s.center + s.displacement));
        let shot = capture(&mut s.app, &s.image, 3);
        let mut q = s.app.world_mut().query::<(&Camera, &GlobalTransform)>();
        let (camera, at) = q.single(s.app.world()).unwrap();
        let project = |p: Vec3| camera.world_to_viewport(at, p).unwrap();
        let rest = project(s.center);
        let now = project(s.center + s.displacement);
        // The radius sphere's projected radius, in pixels (at its centre's depth).
        let side = (s.center + s.displacement) + at.right() * 0.3;
        let radius_px = (project(side) - now).length();
        (shot, rest, now, radius_px)
    };
    let (effector_shot, rest, now, radius_px) = shoot(true, false);
    save(&effector_shot, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_gizmos_effector.png"));
    let magenta = pixels_of(&effector_shot, [255, 0, 255]);
    let segment_distance = |p: Vec2| {
        let d = now - rest;
        let t = ((p - rest).dot(d) / d.length_squared().max(1e-9)).clamp(0.0, 1.0);
        (p - (rest + d * t)).length()
    };
    let off: Vec<_> = magenta
        .iter()
        .map(|p| p.as_vec2() + 0.5)
        .filter(|&p| (p - now).length() > radius_px + 3.0 && segment_distance(p) > 3.0)
        .collect();
    let (hull_shot, ..) = shoot(false, true);
    save(&hull_shot, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_gizmos_hull.png"));
    let red = pixels_of(&hull_shot, [255, 0, 0]);
    // The silhouette from the effector shot (the same pose; at 64² the
    // wireframe covers the whole surface).
    let green = pixels_of(&effector_shot, [0, 255, 0]);
    let extent = |ps: &[UVec2]| ps.iter().fold((UVec2::MAX, UVec2::ZERO), |(lo, hi), &p| (lo.min(p), hi.max(p)));
    let ((red_lo, red_hi), (green_lo, green_hi)) = (extent(&red), extent(&green));
    let (none_effectors, none_hulls) = {
        let (shot, ..) = shoot(false, false);
        (pixels_of(&shot, [255, 0, 255]).len(), pixels_of(&shot, [255, 0, 0]).len())
    };
    println!(
        "gizmos: {} effector pixels, {} off its sphere ({radius_px:.1} px) and arrow; hull wireframe {} pixels spanning {red_lo}..{red_hi}, the silhouette {green_lo}..{green_hi}; switched off: {none_effectors} and {none_hulls}",
        magenta.len(),
        off.len(),
        red.len()
    );
    assert!(magenta.len() > 30, "the effector's gizmos must show ({} pixels)", magenta.len());
    assert!(off.is_empty(), "effector gizmo pixels off the sphere and arrow: {off:?}");
    assert!(red.len() > 100 && green.len() > 300, "{} hull pixels, {} surface pixels", red.len(), green.len());
    let within = |v: u32, lo: u32, hi: u32| v + 1 >= lo && v <= hi + 1;
    assert!(
        within(green_lo.x, red_lo.x, red_hi.x)
            && within(green_hi.x, red_lo.x, red_hi.x)
            && within(green_lo.y, red_lo.y, red_hi.y)
            && within(green_hi.y, red_lo.y, red_hi.y),
        "the hull's wireframe must hold the silhouette"
    );
    let (grow, span) = ((red_hi - red_lo).as_vec2(), (green_hi - green_lo).as_vec2());
    assert!(grow.cmple(span * 1.35 + 2.0).all(), "the hull's wireframe spans {grow}, the silhouette {span}");
    assert_eq!((none_effectors, none_hulls), (0, 0), "switched off, nothing drawn");
}

/// Where egui drew a text that `text` accepts in `output`: its label's centre.
fn egui_text_where(
    output: &bevy_nlst::inspector::egui::FullOutput,
    text: &dyn Fn(&str) -> bool,
) -> Option<bevy_nlst::inspector::egui::Pos2> {
    use bevy_nlst::inspector::egui::epaint::Shape;
    fn find(shape: &Shape, text: &dyn Fn(&str) -> bool) -> Option<bevy_nlst::inspector::egui::Pos2> {
        match shape {
            Shape::Text(t) if text(t.galley.text()) => Some(t.pos + t.galley.rect.center().to_vec2()),
            Shape::Vec(shapes) => shapes.iter().find_map(|s| find(s, text)),
            _ => None,
        }
    }
    output.shapes.iter().find_map(|c| find(&c.shape, text))
}

/// Where egui drew exactly `text`.
fn egui_text_centre(
    output: &bevy_nlst::inspector::egui::FullOutput,
    text: &str,
) -> Option<bevy_nlst::inspector::egui::Pos2> {
    egui_text_where(output, &|t| t == text)
}

/// Runs the inspector's contents on `world` in egui `frames` times with
/// `events` in the first, returning the last frame's output.
fn run_inspector_ui(
    ctx: &bevy_nlst::inspector::egui::Context,
    world: &mut World,
    events: Vec<bevy_nlst::inspector::egui::Event>,
) -> bevy_nlst::inspector::egui::FullOutput {
    use bevy_nlst::inspector::egui;
    let input = egui::RawInput {
        screen_rect: Some(egui::Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(480.0, 4000.0))),
        events,
        ..default()
    };
    let mut output = ctx.run_ui(input, |ui| bevy_nlst::inspector::inspector_ui(ui, world));
    // No renderer here to take the font atlas.
    output.textures_delta.clear();
    output
}

/// Clicks egui at the centre of the label `text` (pointer moved, pressed,
/// released over two frames), as a user would.
fn click_inspector_label(ctx: &bevy_nlst::inspector::egui::Context, world: &mut World, text: &str) {
    click_inspector_where(ctx, world, &|t| t == text, text);
}

/// Clicks the first label that `text` accepts.
fn click_inspector_where(
    ctx: &bevy_nlst::inspector::egui::Context,
    world: &mut World,
    text: &dyn Fn(&str) -> bool,
    what: &str,
) {
    use bevy_nlst::inspector::egui;
    let output = run_inspector_ui(ctx, world, Vec::new());
    let pos = egui_text_where(&output, text).unwrap_or_else(|| panic!("the inspector shows no label {what:?}"));
    let button = |pressed| egui::Event::PointerButton {
        pos,
        button: egui::PointerButton::Primary,
        pressed,
        modifiers: egui::Modifiers::NONE,
    };
    let _ = run_inspector_ui(ctx, world, vec![egui::Event::PointerMoved(pos), button(true)]);
    let _ = run_inspector_ui(ctx, world, vec![button(false)]);
    // Whatever the click opened has finished opening (egui animates it).
    for _ in 0..30 {
        let _ = run_inspector_ui(ctx, world, Vec::new());
    }
}

#[test]
fn inspector_runs_headless_for_100_frames_and_edits_through_its_panel() {
    // The plugin with its inspector, the round trip's authored blob (a twist
    // layer, a grab and a bend effector) and a lattice cage: 100 frames
    // rendered headless, the panel drawn over the image. Then the panel
    // itself, clicked as a user would (egui input at its labels' places):
    // a gizmo toggle, a settings flag, the method's chooser, and a
    // layer's field through reflection.
    use bevy_nlst::inspector::{NlstInspector, NlstInspectorPlugin, egui};
    let mut app = support::app::headless_app_with(|app| {
        app.add_plugins(NlstInspectorPlugin);
    });
    let blob = spawn_authored_blob(&mut app);
    let boxed =
        app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::cuboid(DVec3::splat(0.3))).unwrap());
    let cube = app.world_mut().spawn((SdfShape(boxed), Transform::from_xyz(-0.9, 0.0, 0.0), Name::new("cube"))).id();
    let cage = LatticeCage { min: Vec3::splat(-0.4), max: Vec3::splat(0.4), resolution: UVec3::splat(2) };
    cage.spawn(&mut app.world_mut().commands(), cube);
    app.world_mut().flush();
    let n = 128;
    let (_, image) =
        spawn_camera(&mut app, n, n, Vec3::new(0.0, 0.4, 3.2), Vec3::new(0.0, 0.1, 0.0), TextureFormat::Rgba8UnormSrgb);
    for _ in 0..100 {
        app.update();
    }
    let with_panel = capture(&mut app, &image, 0);
    save(&with_panel, &format!("{}/plugin_inspector_open.png", env!("CARGO_TARGET_TMPDIR")));
    app.world_mut().resource_mut::<NlstInspector>().open = false;
    let without = capture(&mut app, &image, 4);
    save(&without, &format!("{}/plugin_inspector_closed.png", env!("CARGO_TARGET_TMPDIR")));
    // The panel's window sits at the top left: there the images differ; with
    // it closed, the objects show.
    let differ = |x0: u32, y0: u32, x1: u32, y1: u32| {
        let mut count = 0;
        for y in y0..y1 {
            for x in x0..x1 {
                count += usize::from(pixel(&with_panel, x, y) != pixel(&without, x, y));
            }
        }
        count
    };
    let panel = differ(8, 8, 40, 40);
    assert!(panel > 32 * 32 * 9 / 10, "the panel covers its corner of the image: {panel} of 1,024 pixels changed");
    let green =
        (0..n).flat_map(|y| (0..n).map(move |x| (x, y))).filter(|&(x, y)| pixel(&without, x, y)[1] > 200).count();
    assert!(green > 200, "the blob is drawn: {green} green pixels");

    // The panel's own widgets, on the app's world.
    let ctx = egui::Context::default();
    let world = app.world_mut();
    assert!(!world.resource::<NlstGizmos>().hulls);
    click_inspector_label(&ctx, world, "hulls");
    assert!(world.resource::<NlstGizmos>().hulls, "clicking the panel's \"hulls\" box turns the hull gizmos on");
    assert!(world.resource::<NlstSettings>().rasterise_starts);
    click_inspector_label(&ctx, world, "rasterise starts");
    assert!(!world.resource::<NlstSettings>().rasterise_starts, "clicking \"rasterise starts\" turns it off");
    // The method's chooser: open it, choose the undeformed tracer.
    click_inspector_label(&ctx, world, "Nlst");
    click_inspector_label(&ctx, world, "Undeformed");
    assert_eq!(world.resource::<NlstSettings>().method, NlstMethod::Undeformed, "the chooser sets the method");
    // Each object opens (its header clicked) on its figures and layers.
    click_inspector_where(&ctx, world, &|t| t.starts_with("cube ("), "cube");
    click_inspector_where(&ctx, world, &|t| t.starts_with("SDF object "), "the blob");
    let output = run_inspector_ui(&ctx, world, Vec::new());
    for label in [
        "hull triangles",
        "Kelvinlet effector ",
        "bend effector ",
        "layer ",
        "lattice cage ",
        "rate",
        "curvature",
        "radius",
    ] {
        let shown = egui_text_where(&output, &|t| t == label || (label.ends_with(' ') && t.starts_with(label)));
        if shown.is_none() {
            let all = std::cell::RefCell::new(Vec::new());
            egui_text_where(&output, &|t| {
                all.borrow_mut().push(t.to_string());
                false
            });
            panic!("the inspector shows no {label:?}, only {all:?}");
        }
    }
    let triangles = world.get::<ComputedSdfHull>(cube).unwrap().triangle_count();
    assert!(
        triangles > 0 && egui_text_centre(&output, &triangles.to_string()).is_some(),
        "the cube's {triangles} triangles shown"
    );
    // Deformer layers reflect field by field: the twist layer's rate by its path.
    let twist_layer = world
        .query::<(Entity, &SdfDeformer)>()
        .iter(world)
        .find(|(_, d)| d.order == 0 && matches!(d.deformer, Deformer::Twist(_)))
        .map(|(e, _)| e)
        .expect("the twist layer");
    let before = world.get::<ComputedSdfHull>(blob).unwrap().stack_generation();
    {
        use bevy::reflect::GetPath;
        let mut layer = world.get_mut::<SdfDeformer>(twist_layer).unwrap();
        *layer.reflect_path_mut("deformer.0.rate").unwrap().try_downcast_mut::<f64>().unwrap() = 0.3;
    }
    app.world_mut().resource_mut::<NlstSettings>().method = NlstMethod::Nlst;
    app.update();
    let world = app.world();
    assert!(matches!(&world.get::<SdfDeformer>(twist_layer).unwrap().deformer, Deformer::Twist(t) if t.rate == 0.3));
    assert!(world.get::<ComputedSdfHull>(blob).unwrap().stack_generation() > before, "the edited layer is re-encoded");
}

#[test]
fn inspector_object_stats_count_each_objects_pixels_where_the_image_shows_them() {
    // The grabbed sphere (green) and a plain sphere beside it (red), with the
    // per-object figures on: each object's hit pixels read back from the GPU
    // equal the pixels of its colour in the image, and the grabbed one's the
    // CPU's NLST hits of its scene; each hit cost at least one SDF
    // evaluation, only the deformed object evaluates Jacobians, and (with
    // timestamps) each trace is timed.
    const N: u32 = 96;
    let scene = load_scene("grabbed_sphere");
    let cam = scene.camera.clone();
    let mut app = headless_app();
    app.world_mut().resource_mut::<NlstSettings>().object_stats = true;
    let grabbed = spawn_scene(&mut app, &scene, unlit_sdf(Color::srgb(0.0, 1.0, 0.0)));
    let ball = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.4)).unwrap());
    let plain = app
        .world_mut()
        .spawn((SdfShape(ball), unlit_sdf(Color::srgb(1.0, 0.0, 0.0)), Transform::from_xyz(-1.9, -0.6, 0.0)))
        .id();
    let (_, image) =
        spawn_camera(&mut app, N, N, cam.eye.as_vec3(), cam.target.as_vec3(), TextureFormat::Rgba8UnormSrgb);
    let shot = capture(&mut app, &image, 3);
    // The figures come back a frame or two after their frame; the scene is
    // still. Each object's fastest trace over the frames is its time: other
    // work on the machine (tests run side by side on lavapipe's threads) can
    // only lengthen a frame's.
    let stats = |app: &App, e: Entity| *app.world().get::<NlstObjectStats>(e).expect("the object's figures");
    let mut fastest = [f64::INFINITY; 2];
    for frame in 0..24 {
        app.update();
        if frame >= 4 {
            for (best, e) in fastest.iter_mut().zip([grabbed, plain]) {
                *best = best.min(stats(&app, e).gpu_ms);
            }
        }
    }
    save(&shot, &format!("{}/plugin_object_stats.png", env!("CARGO_TARGET_TMPDIR")));
    let count = |rgb: [u8; 3]| (0..N * N).filter(|i| pixel(&shot, i % N, i / N)[..3] == rgb).count() as u64;
    let (green, red) = (count([0, 255, 0]), count([255, 0, 0]));
    let (g, r) = (stats(&app, grabbed), stats(&app, plain));
    println!("grabbed: {g:?}, {green} green pixels; plain: {r:?}, {red} red pixels");
    let cpu = scene.prepare().unwrap().render(nlst::trace::Method::Nlst, N);
    let cpu_hits = cpu.pixels.iter().filter(|p| p.outcome == nlst::trace::Outcome::Hit).count() as u64;
    assert!(green > 500 && red > 100, "both objects are on screen");
    assert_eq!(g.hit_pixels, green, "the grabbed sphere's hits are its pixels in the image");
    assert_eq!(r.hit_pixels, red, "the plain sphere's hits are its pixels in the image");
    assert!(
        g.hit_pixels.abs_diff(cpu_hits) <= cpu_hits / 100,
        "GPU hits {} against the CPU's {cpu_hits}",
        g.hit_pixels
    );
    for s in [g, r] {
        assert!(s.pixels >= s.hit_pixels && s.sdf_evaluations >= s.hit_pixels, "{s:?}");
        assert_eq!(s.fold_over_pixels, 0, "no fold-over in these scenes: {s:?}");
    }
    assert!(g.jacobian_evaluations >= g.hit_pixels, "the grab's Jacobian along every hit ray: {g:?}");
    assert_eq!(r.jacobian_evaluations, 0, "no deformation, no Jacobian: {r:?}");
    // Each trace timed where the device has timestamps: the grab's, with
    // 14 times the plain sphere's hits, takes longer at its fastest.
    let device = app.world().resource::<bevy::render::renderer::RenderDevice>();
    if device.features().contains(bevy::render::render_resource::WgpuFeatures::TIMESTAMP_QUERY) {
        let [g_ms, r_ms] = fastest;
        println!("fastest traces: grabbed {g_ms} ms, plain {r_ms} ms");
        assert!(r_ms > 0.0 && g_ms > r_ms, "fastest GPU times {g_ms} and {r_ms} ms");
    }
}

/// Bytes the device holds in the staging belt's chunks (wgpu names their
/// allocations by this label).
fn staging_belt_bytes(app: &App) -> u64 {
    let device = app.world().resource::<bevy::render::renderer::RenderDevice>();
    let Some(report) = device.wgpu_device().generate_allocator_report() else { return 0 };
    report.allocations.iter().filter(|a| a.name.contains("StagingBelt")).map(|a| a.size).sum()
}

#[test]
fn per_frame_writes_go_through_a_staging_belt_that_stops_growing() {
    let mut app = headless_app();
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.2)).unwrap());
    let mut grabs = Vec::new();
    for i in 0..30 {
        let at = Vec3::new((i % 6) as f32 * 0.5 - 1.25, (i / 6) as f32 * 0.5 - 1.0, 0.0);
        let shape = app
            .world_mut()
            .spawn((SdfShape(sdf.clone()), unlit_sdf(Color::srgb(0.0, 1.0, 0.0)), Transform::from_translation(at)))
            .id();
        if i % 3 == 0 {
            let grab = Kelvinlet::grab(DVec3::new(0.0, 0.2, 0.0), 0.15, DVec3::new(0.0, 0.1, 0.0));
            grabs.push(app.world_mut().spawn((SdfDeformer::new(Deformer::Kelvinlet(grab), 0), DeformerOf(shape))).id());
        }
    }
    let (_, image) =
        spawn_camera(&mut app, 64, 64, Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    // Every object moves and every grab changes, every frame.
    let mut frame = 0;
    let mut run = |app: &mut App, frames: usize| {
        for _ in 0..frames {
            frame += 1;
            let t = frame as f32 * 0.05;
            let mut shapes = app.world_mut().query_filtered::<&mut Transform, With<SdfShape>>();
            for mut transform in shapes.iter_mut(app.world_mut()) {
                transform.rotation = Quat::from_rotation_y(t);
            }
            for &grab in &grabs {
                if let Some(mut d) = app.world_mut().get_mut::<SdfDeformer>(grab) {
                    let pull = DVec3::new(0.05 * (t as f64).sin(), 0.1, 0.0);
                    d.deformer = Deformer::Kelvinlet(Kelvinlet::grab(DVec3::new(0.0, 0.2, 0.0), 0.15, pull));
                }
            }
            app.update();
        }
    };
    run(&mut app, 40);
    let settled = staging_belt_bytes(&app);
    run(&mut app, 160);
    let later = staging_belt_bytes(&app);
    let shot = capture(&mut app, &image, 1);
    save(&shot, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_staging_belt.png"));
    println!("staging belt: {settled} bytes after 40 frames, {later} after 200");
    assert!(green_pixels(&shot) > 300, "the objects are drawn: {} pixels", green_pixels(&shot));
    assert!(settled > 0, "the frame's writes are staged through the belt");
    // A belt whose chunks never came back would add one (256 KiB) a frame.
    assert!(later <= settled, "the belt grew from {settled} to {later} bytes over 160 frames");
}

/// Where the CPU's NLST hits any of `shapes` (each placed at its offset)
/// through `camera`, at `n × n`, row by row.
fn cpu_hit_mask_of_shapes(shapes: &[(SdfNode, Vec3)], camera: &nlst::frame::Camera, n: u32) -> Vec<bool> {
    let base = load_scene("grabbed_sphere");
    let mut mask = vec![false; (n * n) as usize];
    for (shape, at) in shapes {
        let scene = nlst::scene::Scene {
            shape: shape.clone().translate(at.as_dvec3()),
            deformations: Default::default(),
            camera: camera.clone(),
            ..base.clone()
        };
        for (m, hit) in mask.iter_mut().zip(cpu_hit_mask(&scene, camera.clone(), n)) {
            *m |= hit;
        }
    }
    mask
}

#[test]
fn shapes_without_layers_share_the_program_arena_and_draw_where_the_cpu_says() {
    // Different shapes without layers are traced from one arena of their
    // programs, each at its own layout (program_arena.rs): a shape drawn
    // with another's program or box would differ from the CPU by its
    // silhouette. A shape replaced by a new one takes the slot it freed,
    // its program written after the others'. The interpreter draws: it
    // reads each program from the arena (a specialised tracer has its
    // program as code). Each shape is meshed in the frame it is spawned, so
    // that a batch joins the arena in one frame, as the counts of its builds
    // below assume (meshed in the background they join as they are done,
    // and the arena grows in more steps).
    const N: u32 = 64;
    let camera = nlst::frame::Camera {
        eye: DVec3::new(0.0, 0.4, 5.0),
        target: DVec3::ZERO,
        fov_y_degrees: 45.0,
        ..load_scene("grabbed_sphere").camera
    };
    let mut app = headless_app();
    app.insert_resource(NlstSettings { specialise_programs: false, build_hulls_in_background: false, ..default() });
    let (_, image) =
        spawn_camera(&mut app, N, N, camera.eye.as_vec3(), camera.target.as_vec3(), TextureFormat::Rgba8UnormSrgb);
    let spawn = |app: &mut App, shape: &SdfNode, at: Vec3| {
        let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(shape.clone()).unwrap());
        let material = unlit_sdf(Color::srgb(0.0, 1.0, 0.0));
        app.world_mut().spawn((SdfShape(sdf), material, Transform::from_translation(at))).id()
    };
    let mut shapes = vec![
        (SdfNode::sphere(0.45), Vec3::new(-1.3, 0.0, 0.0)),
        (SdfNode::rounded_box(DVec3::new(0.3, 0.5, 0.25), 0.05), Vec3::ZERO),
        (SdfNode::torus(0.4, 0.15), Vec3::new(1.3, 0.2, 0.0)),
    ];
    let mut entities: Vec<Entity> = shapes.iter().map(|(s, at)| spawn(&mut app, s, *at)).collect();
    for round in 0..2 {
        let shot = capture(&mut app, &image, 3);
        save(&shot, &format!("{}/plugin_program_arena_{round}.png", env!("CARGO_TARGET_TMPDIR")));
        let mask = cpu_hit_mask_of_shapes(&shapes, &camera, N);
        let hits = mask.iter().filter(|&&h| h).count();
        let wrong = mask_differences(&shot, UVec2::ZERO, N, &mask);
        println!("round {round}: {wrong} of {} pixels differ from the CPU ({hits} hits)", N * N);
        assert!(hits > 300, "the shapes must be on screen ({hits} CPU hits)");
        assert!(wrong * 200 <= (N * N) as usize, "round {round}: {wrong} pixels differ from the CPU");
        // The middle shape replaced by another, a fourth added.
        app.world_mut().despawn(entities.remove(1));
        let replacements = [
            (SdfNode::cylinder(0.25, 0.55), Vec3::new(0.0, 0.1, 0.0)),
            (SdfNode::ellipsoid(DVec3::new(0.35, 0.2, 0.3)), Vec3::new(0.0, -0.95, 0.0)),
        ];
        shapes.remove(1);
        for (s, at) in replacements {
            entities.push(spawn(&mut app, &s, at));
            shapes.push((s, at));
        }
    }
    // Then 14 more shapes (spheres of 14 sizes) join: past the arena's first
    // room (16 slots), so its buffers are made anew once; then all but two
    // leave, and their slots are no longer drawn.
    let check = |app: &mut App, shapes: &[(SdfNode, Vec3)], phase: &str| {
        let shot = capture(app, &image, 3);
        save(&shot, &format!("{}/plugin_program_arena_{phase}.png", env!("CARGO_TARGET_TMPDIR")));
        let mask = cpu_hit_mask_of_shapes(shapes, &camera, N);
        let wrong = mask_differences(&shot, UVec2::ZERO, N, &mask);
        println!("{phase}: {wrong} of {} pixels differ from the CPU", N * N);
        assert!(wrong * 200 <= (N * N) as usize, "{phase}: {wrong} pixels differ from the CPU");
        app.world().resource::<NlstDiagnostics>().program_arena_builds
    };
    assert_eq!(
        check(&mut app, &shapes, "joined"),
        1,
        "shapes that join an arena with room are written into it, not gathered anew"
    );
    for k in 0..14 {
        let s = SdfNode::sphere(0.13 + 0.003 * k as f64);
        let at = Vec3::new(-1.65 + 0.55 * (k % 7) as f32, if k < 7 { 1.4 } else { -1.45 }, 0.0);
        entities.push(spawn(&mut app, &s, at));
        shapes.push((s, at));
    }
    assert_eq!(check(&mut app, &shapes, "grown"), 2, "19 shapes: the arena's buffers made anew once, twice as large");
    for e in entities.drain(2..) {
        app.world_mut().despawn(e);
    }
    shapes.truncate(2);
    assert_eq!(check(&mut app, &shapes, "left"), 2, "shapes leaving free their slots in place");
    // 120 rounded boxes join (the buffers made anew, larger) and leave: the
    // programs gone then outweigh those drawn, and the arena is packed anew.
    let boxes: Vec<Entity> = (0..120)
        .map(|k| {
            let s = SdfNode::rounded_box(DVec3::splat(0.05 + 0.0005 * k as f64), 0.01);
            let at = Vec3::new(-2.0 + 0.35 * (k % 12) as f32, -1.5 + 0.35 * (k / 12) as f32, -2.0);
            spawn(&mut app, &s, at)
        })
        .collect();
    capture(&mut app, &image, 3);
    assert_eq!(app.world().resource::<NlstDiagnostics>().program_arena_builds, 3, "122 shapes: made anew once more");
    for e in boxes {
        app.world_mut().despawn(e);
    }
    assert_eq!(check(&mut app, &shapes, "packed"), 4, "the programs gone outweigh those drawn: packed anew");
}

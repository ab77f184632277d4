//! Sculpting an SDF object with the pointer, through the picking backend and
//! effector entities. Press on the blob and drag: a `KelvinletEffector` is
//! spawned where the pointer hit the surface (a child of the blob) and
//! dragged in the camera's plane, grabbing the surface along. Hold Shift
//! while pressing to twist instead. The mouse wheel sizes the brush (the
//! stroke under way, and the next ones). Every stroke stays. The inspector
//! shows each stroke's effector (a press on its window does not sculpt).
//!
//! With a display it opens a window. Otherwise it plays a scripted session
//! (two grabs and a twist, each picked with `SdfRayCast` at a pixel as a
//! press would be) and writes its frames to `out/sculpt/`:
//!
//! ```sh
//! cargo run --example sculpt
//! ```

use std::time::Duration;

use bevy::camera::RenderTarget;
use bevy::input::mouse::MouseWheel;
use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use bevy_nlst::prelude::*;

/// Headless: the frames' size.
const SIZE: u32 = 384;

/// The stroke under way, and the brush size for the next ones.
#[derive(Resource)]
struct Brush {
    stroke: Option<Stroke>,
    radius: f32,
}

/// A stroke: its effector, the camera it was picked through, and the
/// distance from the camera to where it started (a pixel of drag is that
/// distance times the camera's pixel angle, in the world).
#[derive(Clone, Copy)]
struct Stroke {
    effector: Entity,
    camera: Entity,
    distance: f32,
}

/// The sculpted shape.
#[derive(Component)]
struct Blob;

fn main() {
    let mut app = App::new();
    let windowed = bevy_nlst::headless::add_window_or_headless_plugins(&mut app, Duration::from_millis(100));
    app.add_plugins((NlstPlugin, NlstPickingPlugin))
        .insert_resource(Brush { stroke: None, radius: 0.35 })
        .add_systems(Startup, setup)
        .add_systems(Update, resize_brush);
    if windowed {
        app.add_plugins(NlstInspectorPlugin);
        app.add_systems(Startup, |mut commands: Commands| {
            commands.spawn((Camera3d::default(), bevy::camera::Hdr, camera_transform()));
        });
        app.run();
    } else {
        run_headless(app);
    }
}

fn camera_transform() -> Transform {
    Transform::from_xyz(0.0, 1.2, 3.4).looking_at(Vec3::new(0.0, 0.7, 0.0), Vec3::Y)
}

fn setup(
    mut commands: Commands,
    mut sdfs: ResMut<Assets<Sdf>>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
) {
    let shape = sdfs.add(Sdf::new(SdfNode::sphere(0.7)).unwrap());
    commands
        .spawn((
            SdfShape(shape),
            SdfMaterial { base_color: Color::srgb(0.85, 0.55, 0.35), perceptual_roughness: 0.5, ..default() },
            Transform::from_xyz(0.0, 0.75, 0.0),
            Blob,
        ))
        .observe(begin_stroke)
        .observe(drag_stroke)
        .observe(|_: On<Pointer<DragEnd>>, mut brush: ResMut<Brush>| brush.stroke = None);
    commands.spawn((
        Mesh3d(meshes.add(Plane3d::default().mesh().size(6.0, 6.0))),
        MeshMaterial3d(materials.add(Color::srgb(0.5, 0.52, 0.58))),
    ));
    commands.spawn((
        DirectionalLight { illuminance: 8_000.0, shadow_maps_enabled: true, ..default() },
        Transform::from_xyz(2.0, 4.0, 2.0).looking_at(Vec3::ZERO, Vec3::Y),
    ));
}

/// A press on the blob: an effector where the pointer hit it.
fn begin_stroke(
    press: On<Pointer<DragStart>>,
    mut commands: Commands,
    keys: Res<ButtonInput<KeyCode>>,
    mut brush: ResMut<Brush>,
    shapes: Query<&GlobalTransform, With<Blob>>,
) {
    let (Some(point), Ok(shape)) = (press.hit.position, shapes.get(press.entity)) else { return };
    let twist = keys.any_pressed([KeyCode::ShiftLeft, KeyCode::ShiftRight]);
    let effector = spawn_effector(&mut commands, press.entity, shape, point, twist, brush.radius);
    brush.stroke = Some(Stroke { effector, camera: press.hit.camera, distance: press.hit.depth });
}

/// A drag: the stroke's effector follows the pointer.
fn drag_stroke(
    drag: On<Pointer<Drag>>,
    brush: Res<Brush>,
    cameras: Query<(&Camera, &Projection, &GlobalTransform)>,
    shapes: Query<&GlobalTransform, With<Blob>>,
    mut effectors: Query<(&KelvinletEffector, &mut Transform)>,
) {
    let (Some(stroke), Ok((camera, projection, eye)), Ok(shape)) = (
        brush.stroke,
        brush.stroke.map_or(Err(()), |s| cameras.get(s.camera).map_err(|_| ())),
        shapes.get(drag.entity),
    ) else {
        return;
    };
    if let Ok((effector, mut at)) = effectors.get_mut(stroke.effector) {
        move_effector(effector, &mut at, shape, eye, pixel_angle(camera, projection), stroke, drag.delta);
    }
}

/// Spawns a stroke's effector at `point` (world) on `shape`, resting there.
fn spawn_effector(
    commands: &mut Commands,
    entity: Entity,
    shape: &GlobalTransform,
    point: Vec3,
    twist: bool,
    radius: f32,
) -> Entity {
    let local = shape.affine().inverse().transform_point3(point);
    let brush = if twist { EffectorBrush::Twist } else { EffectorBrush::Grab };
    let effector = KelvinletEffector { brush, radius, steps: 4, ..default() };
    commands.spawn((effector, Transform::from_translation(local), DeformerOf(entity), ChildOf(entity))).id()
}

/// Moves a stroke's effector by a drag of `delta` pixels: a grab along the
/// camera's plane, a twist about the camera's view axis.
fn move_effector(
    effector: &KelvinletEffector,
    at: &mut Transform,
    shape: &GlobalTransform,
    eye: &GlobalTransform,
    pixel_angle: f32,
    stroke: Stroke,
    delta: Vec2,
) {
    let to_local = shape.affine().inverse();
    match effector.brush {
        EffectorBrush::Twist => {
            let axis = to_local.transform_vector3(*eye.forward()).normalize_or(Vec3::Z);
            at.rotation = Quat::from_axis_angle(axis, -delta.x * 0.02) * at.rotation;
        }
        _ => {
            let world = (eye.right() * delta.x - eye.up() * delta.y) * stroke.distance * pixel_angle;
            at.translation += to_local.transform_vector3(world);
        }
    }
}

/// The angle one pixel of a perspective camera spans.
fn pixel_angle(camera: &Camera, projection: &Projection) -> f32 {
    match (projection, camera.logical_viewport_size()) {
        (Projection::Perspective(p), Some(size)) if size.y > 0.0 => p.fov / size.y,
        _ => 0.002,
    }
}

/// The wheel sizes the brush: the stroke under way and the next ones.
fn resize_brush(
    mut wheel: MessageReader<MouseWheel>,
    mut brush: ResMut<Brush>,
    mut effectors: Query<&mut KelvinletEffector>,
) {
    for event in wheel.read() {
        brush.radius = (brush.radius * 1.1f32.powf(event.y)).clamp(0.05, 2.0);
        if let Some(mut effector) = brush.stroke.and_then(|s| effectors.get_mut(s.effector).ok()) {
            effector.radius = brush.radius;
        }
    }
}

/// The scripted session: each stroke picked at a pixel with `SdfRayCast` (as
/// the backend picks a press), then dragged a few pixels a frame.
fn run_headless(mut app: App) {
    app.finish();
    app.cleanup();
    let target = Image::new_target_texture(SIZE, SIZE, TextureFormat::Rgba8UnormSrgb, None);
    let image = app.world_mut().resource_mut::<Assets<Image>>().add(target);
    let camera = app
        .world_mut()
        .spawn((Camera3d::default(), bevy::camera::Hdr, RenderTarget::Image(image.clone().into()), camera_transform()))
        .id();
    let dir = std::path::Path::new("out/sculpt");
    std::fs::create_dir_all(dir).expect("out/sculpt");
    let start = std::time::Instant::now();
    println!("sculpt: building the hull and compiling pipelines (a software renderer takes a while) ...");
    for _ in 0..5 {
        app.update();
    }
    let mut frame = 0;
    // The first frame and each stroke's last, side by side at the end.
    let mut kept = Vec::new();
    let mut save = |app: &mut App| {
        let path = dir.join(format!("frame_{frame:02}.png"));
        let shot = bevy_nlst::headless::capture(app, &image, 100).expect("a screenshot within 100 updates");
        shot.clone().try_into_dynamic().expect("an RGBA8 image").to_rgba8().save(&path).expect("the PNG written");
        println!("wrote {} ({:.0} s)", path.display(), start.elapsed().as_secs_f64());
        if frame % 3 == 0 {
            kept.push(shot);
        }
        frame += 1;
    };
    save(&mut app);
    // (pixel pressed, drag per frame in pixels, frames, twist)
    let strokes = [
        (Vec2::new(0.5, 0.3), Vec2::new(0.0, -24.0), 3, false),
        (Vec2::new(0.72, 0.5), Vec2::new(24.0, 4.0), 3, false),
        (Vec2::new(0.38, 0.62), Vec2::new(30.0, 0.0), 3, true),
    ];
    for (k, (pressed, delta, frames, twist)) in strokes.into_iter().enumerate() {
        let position = pressed * SIZE as f32;
        let pressed = app.world_mut().run_system_cached_with(press_at, (camera, position, twist));
        let Some(stroke) = pressed.ok().flatten() else {
            println!("sculpt: stroke {} missed the blob at {position}", k + 1);
            continue;
        };
        println!(
            "sculpt: stroke {} of {}: {} at pixel {position}",
            k + 1,
            strokes.len(),
            if twist { "twist" } else { "grab" }
        );
        for _ in 0..frames {
            app.world_mut().run_system_cached_with(drag_step, (stroke, delta)).expect("the drag step runs");
            save(&mut app);
        }
    }
    let strip = dir.join("strip.png");
    side_by_side(&kept).try_into_dynamic().expect("an RGBA8 image").to_rgba8().save(&strip).expect("the PNG written");
    println!("sculpt: {frame} headless frames ({SIZE}x{SIZE}) and {} in {}", strip.display(), dir.display());
}

/// Equal-sized RGBA8 images in a row.
fn side_by_side(images: &[Image]) -> Image {
    let (w, h) = (SIZE as usize, SIZE as usize);
    let mut data = Vec::with_capacity(4 * w * h * images.len());
    for y in 0..h {
        for image in images {
            data.extend_from_slice(&image.data.as_ref().expect("image data")[4 * w * y..4 * w * (y + 1)]);
        }
    }
    let size = bevy::render::render_resource::Extent3d {
        width: (w * images.len()) as u32,
        height: h as u32,
        depth_or_array_layers: 1,
    };
    Image::new(
        size,
        bevy::render::render_resource::TextureDimension::D2,
        data,
        TextureFormat::Rgba8UnormSrgb,
        bevy::asset::RenderAssetUsages::default(),
    )
}

/// A scripted drag of `delta` pixels of the stroke's effector.
fn drag_step(
    In((stroke, delta)): In<(Stroke, Vec2)>,
    cameras: Query<(&Camera, &Projection, &GlobalTransform)>,
    shapes: Query<&GlobalTransform, With<Blob>>,
    mut effectors: Query<(&KelvinletEffector, &mut Transform)>,
) {
    let (Ok((camera, projection, eye)), Ok(shape)) = (cameras.get(stroke.camera), shapes.single()) else { return };
    if let Ok((effector, mut at)) = effectors.get_mut(stroke.effector) {
        move_effector(effector, &mut at, shape, eye, pixel_angle(camera, projection), stroke, delta);
    }
}

/// A scripted press at `position` (pixels) through `camera`: the blob's hit
/// under it, and a stroke's effector there.
fn press_at(
    In((camera, position, twist)): In<(Entity, Vec2, bool)>,
    mut cast: SdfRayCast,
    cameras: Query<(&Camera, &GlobalTransform)>,
    shapes: Query<&GlobalTransform, With<Blob>>,
    mut commands: Commands,
    brush: Res<Brush>,
) -> Option<Stroke> {
    let (view, eye) = cameras.get(camera).ok()?;
    let ray = view.viewport_to_world(eye, position).ok()?;
    let (entity, hit) = cast.cast_ray(ray, &SdfRayCastSettings::default())?;
    let shape = shapes.get(entity).ok()?;
    let effector = spawn_effector(&mut commands, entity, shape, hit.point, twist, brush.radius);
    Some(Stroke { effector, camera, distance: hit.distance })
}

//! Deformed SDF objects among ordinary meshes: a twisting column, a grabbed
//! blob (loaded from `assets/shapes/blob.sdf.ron`) and a bending worm, lit by
//! the scene's lights, seen by an orbiting camera.
//!
//! With the `window` feature and a display it opens a window. Otherwise it
//! renders frames headless and writes them to `out/showcase/` (it prints the
//! paths):
//!
//! ```sh
//! cargo run --release --features window --example showcase
//! ```

use std::sync::{Arc, Mutex};
use std::time::Duration;

use bevy::camera::RenderTarget;
use bevy::prelude::*;
use bevy::render::RenderPlugin;
use bevy::render::render_resource::TextureFormat;
use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured};
use bevy::time::TimeUpdateStrategy;
use bevy::window::ExitCondition;
use bevy_nlst::prelude::*;
use nlst::glam::DVec3;

/// Frames written when headless, and their size.
const FRAMES: u32 = 4;
const SIZE: u32 = 512;

#[derive(Component)]
enum Animated {
    Twist,
    Grab,
    Bend,
}

#[derive(Component)]
struct Orbit;

fn main() {
    let windowed = cfg!(feature = "window")
        && (std::env::var_os("DISPLAY").is_some() || std::env::var_os("WAYLAND_DISPLAY").is_some());
    let mut app = App::new();
    if windowed {
        app.add_plugins(DefaultPlugins);
    } else {
        app.add_plugins(
            DefaultPlugins
                .set(WindowPlugin {
                    primary_window: None,
                    exit_condition: ExitCondition::DontExit,
                    close_when_requested: false,
                    ..default()
                })
                .set(RenderPlugin { synchronous_pipeline_compilation: true, ..default() }),
        )
        // Each frame advances the animation by a fixed step.
        .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_millis(250)));
    }
    app.add_plugins(NlstPlugin).add_systems(Startup, setup).add_systems(Update, (animate, orbit));
    if windowed {
        app.add_systems(Startup, |mut commands: Commands| {
            commands.queue(|world: &mut World| spawn_camera(world, None))
        });
        app.run();
    } else {
        run_headless(app);
    }
}

fn setup(
    mut commands: Commands,
    mut sdfs: ResMut<Assets<Sdf>>,
    assets: Res<AssetServer>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
) {
    let column = sdfs.add(Sdf::new(SdfNode::rounded_box(DVec3::new(0.22, 1.0, 0.22), 0.04)).unwrap());
    let worm =
        sdfs.add(Sdf::new(SdfNode::capsule(DVec3::new(0.0, -0.9, 0.0), DVec3::new(0.0, 0.9, 0.0), 0.2)).unwrap());
    let blob: Handle<Sdf> = assets.load("shapes/blob.sdf.ron");

    let material = |r, g, b| SdfMaterial { base_color: Color::srgb(r, g, b), perceptual_roughness: 0.4, ..default() };
    let column = commands.spawn((SdfShape(column), material(0.9, 0.55, 0.2), Transform::from_xyz(-1.4, 1.0, 0.0))).id();
    commands.spawn((
        SdfDeformer::new(Deformer::Twist(TwistWarp { origin: DVec3::ZERO, axis: DVec3::Y, rate: 1.5 }), 0),
        DeformerOf(column),
        Animated::Twist,
    ));
    let blob = commands.spawn((SdfShape(blob), material(0.3, 0.8, 0.4), Transform::from_xyz(0.0, 0.6, 0.3))).id();
    commands.spawn((
        SdfDeformer::new(Deformer::Kelvinlet(Kelvinlet::grab(DVec3::new(0.0, 0.5, 0.0), 0.4, DVec3::ZERO)), 0),
        DeformerOf(blob),
        Animated::Grab,
    ));
    let worm = commands.spawn((SdfShape(worm), material(0.8, 0.3, 0.5), Transform::from_xyz(1.4, 0.95, 0.0))).id();
    let bend = BendWarp { origin: DVec3::new(0.0, -0.9, 0.0), axis: DVec3::Y, toward: DVec3::X, curvature: 0.0 };
    commands.spawn((SdfDeformer::new(Deformer::Bend(bend), 0), DeformerOf(worm), Animated::Bend));

    // Ordinary meshes: the SDF objects stand on and among them.
    commands.spawn((
        Mesh3d(meshes.add(Plane3d::default().mesh().size(8.0, 8.0))),
        MeshMaterial3d(materials.add(Color::srgb(0.55, 0.55, 0.6))),
        Transform::default(),
    ));
    commands.spawn((
        Mesh3d(meshes.add(Cuboid::from_length(0.6))),
        MeshMaterial3d(materials.add(Color::srgb(0.3, 0.4, 0.9))),
        Transform::from_xyz(0.6, 0.3, 0.9),
    ));
    commands.spawn((
        DirectionalLight { illuminance: 8_000.0, ..default() },
        Transform::from_xyz(3.0, 6.0, 4.0).looking_at(Vec3::ZERO, Vec3::Y),
    ));
    commands
        .spawn((PointLight { intensity: 400_000.0, range: 20.0, ..default() }, Transform::from_xyz(-2.5, 2.5, 2.0)));
    commands.insert_resource(GlobalAmbientLight { brightness: 400.0, ..default() });
}

fn animate(time: Res<Time>, mut deformers: Query<(&mut SdfDeformer, &Animated)>) {
    let t = time.elapsed_secs_f64();
    for (mut d, kind) in &mut deformers {
        match (&mut d.deformer, kind) {
            (Deformer::Twist(w), Animated::Twist) => w.rate = 2.0 * (0.8 * t).sin(),
            (Deformer::Kelvinlet(k), Animated::Grab) => {
                k.brush = KelvinletBrush::Grab {
                    displacement: DVec3::new(0.35 * (1.3 * t).sin(), 0.3 + 0.2 * (0.9 * t).cos(), 0.0),
                }
            }
            (Deformer::Bend(b), Animated::Bend) => b.curvature = 1.2 * (0.7 * t).sin(),
            _ => {}
        }
    }
}

fn orbit(time: Res<Time>, mut cameras: Query<&mut Transform, With<Orbit>>) {
    let a = 0.25 * time.elapsed_secs();
    for mut transform in &mut cameras {
        *transform =
            Transform::from_xyz(5.5 * a.sin(), 2.6, 5.5 * a.cos()).looking_at(Vec3::new(0.0, 0.8, 0.0), Vec3::Y);
    }
}

fn spawn_camera(world: &mut World, target: Option<Handle<Image>>) {
    let mut camera = world.spawn((
        Camera3d::default(),
        Orbit,
        Transform::from_xyz(0.0, 2.6, 5.5).looking_at(Vec3::new(0.0, 0.8, 0.0), Vec3::Y),
    ));
    if let Some(image) = target {
        camera.insert(RenderTarget::Image(image.into()));
    }
}

/// Renders `FRAMES` frames into an image and writes each to a PNG.
fn run_headless(mut app: App) {
    app.finish();
    app.cleanup();
    let image = app.world_mut().resource_mut::<Assets<Image>>().add(Image::new_target_texture(
        SIZE,
        SIZE,
        TextureFormat::Rgba8UnormSrgb,
        None,
    ));
    spawn_camera(app.world_mut(), Some(image.clone()));
    let dir = std::path::Path::new("out/showcase");
    std::fs::create_dir_all(dir).expect("out/showcase");
    // Let the blob load and every hull build (each update renders a frame).
    for _ in 0..50 {
        app.update();
        let mut hulls = app.world_mut().query::<&DeformationHull>();
        if hulls.iter(app.world()).count() == 3 && hulls.iter(app.world()).all(|h| h.generation() > 0) {
            break;
        }
    }
    for frame in 0..FRAMES {
        let done: Arc<Mutex<bool>> = Arc::default();
        let flag = done.clone();
        let path = dir.join(format!("frame_{frame:02}.png"));
        let save_to = path.clone();
        app.world_mut().spawn(Screenshot::image(image.clone())).observe(move |captured: On<ScreenshotCaptured>| {
            let png = captured.image.clone().try_into_dynamic().expect("image").to_rgba8();
            png.save(&save_to).expect("write PNG");
            *flag.lock().unwrap() = true;
        });
        for _ in 0..100 {
            app.update();
            if *done.lock().unwrap() {
                break;
            }
        }
        println!("wrote {}", path.display());
    }
    println!("showcase: {FRAMES} headless frames ({SIZE}x{SIZE}) in {}", dir.display());
}

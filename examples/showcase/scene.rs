//! The showcase scene, shared by the showcase and the frame-time benchmark.

use bevy::camera::RenderTarget;
use bevy::light::{CascadeShadowConfigBuilder, DirectionalLightShadowMap};
use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use bevy_nlst::prelude::*;
use nlst::glam::DVec3;

#[derive(Component)]
pub enum Animated {
    Twist,
    Grab,
    Bend,
}

#[derive(Component)]
pub struct Orbit;

pub fn setup(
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
    // An effector entity: it rests at the blob's top, and moving its
    // Transform (in `animate`) pulls the blob along.
    commands.spawn((
        KelvinletEffector { radius: 0.4, ..default() },
        Transform::from_translation(GRAB_REST),
        DeformerOf(blob),
        ChildOf(blob),
        Animated::Grab,
    ));
    let worm = commands.spawn((SdfShape(worm), material(0.8, 0.3, 0.5), Transform::from_xyz(1.4, 0.95, 0.0))).id();
    let bend =
        BendWarp { origin: DVec3::new(0.0, -0.9, 0.0), axis: DVec3::Y, toward: DVec3::X, curvature: 0.0, region: None };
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
        Transform::from_xyz(0.9, 0.3, 0.7),
    ));
    // The sun casts shadows: SDF objects onto the floor and each other (the
    // column onto the blob), the cube onto the worm. Two cascades of 1024².
    commands.spawn((
        DirectionalLight { illuminance: 8_000.0, shadow_maps_enabled: true, ..default() },
        Transform::from_xyz(-4.0, 5.0, 3.0).looking_at(Vec3::ZERO, Vec3::Y),
        CascadeShadowConfigBuilder {
            num_cascades: 2,
            first_cascade_far_bound: 6.0,
            maximum_distance: 14.0,
            ..default()
        }
        .build(),
    ));
    commands.insert_resource(DirectionalLightShadowMap { size: 1024 });
    commands
        .spawn((PointLight { intensity: 150_000.0, range: 20.0, ..default() }, Transform::from_xyz(-2.5, 2.5, 2.0)));
    commands.insert_resource(GlobalAmbientLight { brightness: 250.0, ..default() });
}

/// Where the blob's grab effector rests, in the blob's space.
const GRAB_REST: Vec3 = Vec3::new(0.0, 0.5, 0.0);

pub fn animate(
    time: Res<Time>,
    mut deformers: Query<(&mut SdfDeformer, &Animated), Without<KelvinletEffector>>,
    mut effectors: Query<&mut Transform, (With<KelvinletEffector>, With<Animated>)>,
) {
    let t = time.elapsed_secs_f64();
    for (mut d, kind) in &mut deformers {
        match (&mut d.deformer, kind) {
            (Deformer::Twist(w), Animated::Twist) => w.rate = 2.0 * (0.8 * t).sin(),
            (Deformer::Bend(b), Animated::Bend) => b.curvature = 1.2 * (0.7 * t).sin(),
            _ => {}
        }
    }
    let t = t as f32;
    for mut transform in &mut effectors {
        transform.translation = GRAB_REST + Vec3::new(0.35 * (1.3 * t).sin(), 0.3 + 0.2 * (0.9 * t).cos(), 0.0);
    }
}

pub fn orbit(time: Res<Time>, mut cameras: Query<&mut Transform, With<Orbit>>) {
    let a = 0.25 * time.elapsed_secs();
    for mut transform in &mut cameras {
        *transform =
            Transform::from_xyz(5.5 * a.sin(), 2.6, 5.5 * a.cos()).looking_at(Vec3::new(0.0, 0.8, 0.0), Vec3::Y);
    }
}

/// Finishes a headless app and adds an orbiting camera rendering into a new
/// `size × size` image, which it returns.
pub fn headless_camera(app: &mut App, size: u32) -> Handle<Image> {
    app.finish();
    app.cleanup();
    let target = Image::new_target_texture(size, size, TextureFormat::Rgba8UnormSrgb, None);
    let image = app.world_mut().resource_mut::<Assets<Image>>().add(target);
    app.world_mut().spawn((
        Camera3d::default(),
        // HDR: tonemapping is then one pass over meshes and SDF objects alike.
        bevy::camera::Hdr,
        Orbit,
        RenderTarget::Image(image.clone().into()),
        Transform::default(),
    ));
    image
}

/// Updates until the blob has loaded, all three hulls are built (new
/// shapes are meshed off the main thread), and a rendered frame has traced
/// all three with no pipeline left compiling (each update renders a frame),
/// at most 200 times.
pub fn wait_for_hulls(app: &mut App) {
    for _ in 0..200 {
        app.update();
        let mut hulls = app.world_mut().query::<&ComputedSdfHull>();
        let built = hulls.iter(app.world()).count() == 3 && hulls.iter(app.world()).all(|h| h.generation() > 0);
        let d = app.world().resource::<NlstDiagnostics>();
        if built && d.traces >= 3 && d.pipelines_compiling == 0 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
}

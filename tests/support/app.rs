//! Headless Bevy apps that render to an image, driven by `update()`, with the
//! image read back by a screenshot.

use bevy::camera::RenderTarget;
use bevy::core_pipeline::tonemapping::{DebandDither, Tonemapping};
use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use bevy_nlst::prelude::*;

/// An app with the default plugins (no window, no log) and the NLST plugin.
pub fn headless_app() -> App {
    headless_app_with(|_| {})
}

/// As [`headless_app`], `setup` run before the app is finished (the render
/// app can be reached only until then: pipelined rendering takes it away).
pub fn headless_app_with(setup: impl FnOnce(&mut App)) -> App {
    let mut app = App::new();
    app.add_plugins(bevy_nlst::headless::headless_default_plugins().disable::<bevy::log::LogPlugin>())
        .add_plugins(NlstPlugin);
    setup(&mut app);
    app.finish();
    app.cleanup();
    app
}

/// A render-target image and a camera looking at `target` from `eye`, with
/// exact colours: no tonemapping, no dithering, no MSAA.
pub fn spawn_camera(
    app: &mut App,
    width: u32,
    height: u32,
    eye: Vec3,
    target: Vec3,
    format: TextureFormat,
) -> (Entity, Handle<Image>) {
    let image = Image::new_target_texture(width, height, format, None);
    let handle = app.world_mut().resource_mut::<Assets<Image>>().add(image);
    let camera = app
        .world_mut()
        .spawn((
            Camera3d::default(),
            Camera { clear_color: ClearColorConfig::Custom(Color::srgb(0.0, 0.0, 1.0)), ..default() },
            RenderTarget::Image(handle.clone().into()),
            Transform::from_translation(eye).looking_at(target, Vec3::Y),
            Tonemapping::None,
            DebandDither::Disabled,
            Msaa::Off,
        ))
        .id();
    (camera, handle)
}

/// Updates until no SDF object waits for its shape's hulls (meshed off the
/// main thread), at least once: the hulls rebuilt and the rest hulls meshed
/// over those updates.
pub fn update_until_meshed(app: &mut App) -> (usize, usize) {
    let (mut rebuilt, mut meshed) = (0, 0);
    let start = std::time::Instant::now();
    loop {
        app.update();
        let d = app.world().resource::<NlstDiagnostics>();
        rebuilt += d.hulls_rebuilt;
        meshed += d.rest_hulls_built;
        if d.objects_waiting == 0 && d.shapes_meshing == 0 {
            return (rebuilt, meshed);
        }
        assert!(start.elapsed().as_secs() < 120, "SDF objects still wait for their hulls after two minutes");
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
}

/// Renders `warmup` frames (at least 4: rendering is pipelined one frame behind
/// and pipelines specialised in a frame are ready in the next), then until a
/// screenshot of `image` arrives.
pub fn capture(app: &mut App, image: &Handle<Image>, warmup: usize) -> Image {
    // Shapes new to the scene are meshed off the main thread: their objects
    // are drawn from the frame after they are done.
    update_until_meshed(app);
    for _ in 0..warmup.max(4) {
        app.update();
    }
    bevy_nlst::headless::capture(app, image, 200).expect("no screenshot after 200 updates")
}

/// The RGBA8 pixel at `(x, y)` of an sRGB 8-bit image.
pub fn pixel(image: &Image, x: u32, y: u32) -> [u8; 4] {
    let w = image.width();
    let data = image.data.as_ref().expect("image data");
    let i = ((y * w + x) * 4) as usize;
    [data[i], data[i + 1], data[i + 2], data[i + 3]]
}

/// Saves an image as PNG for people to look at.
pub fn save(image: &Image, path: &str) {
    let dynamic = image.clone().try_into_dynamic().expect("convertible image");
    let _ = std::fs::create_dir_all(std::path::Path::new(path).parent().unwrap());
    dynamic.to_rgba8().save(path).expect("png");
}

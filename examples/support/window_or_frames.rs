//! How the small feature examples run: in a window where there is a display,
//! else headless, writing a few frames to `out/<name>/` as PNG (saying where,
//! and how long each took: a software renderer compiles the tracers first).
//! `NLST_EXAMPLE_TRACE=1` prints each headless update's time and counters,
//! and at the end each object's GPU figures.

use std::time::Duration;

use bevy::camera::RenderTarget;
use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use bevy_nlst::prelude::*;

/// Headless frames' size.
pub const SIZE: u32 = 384;

/// An app with a window (and the inspector) or headless plugins, the NLST
/// plugin, and a floor and a sun.
pub fn app() -> (App, bool) {
    let mut app = App::new();
    // Headless, each update is 1/20 s of the animation.
    let windowed = bevy_nlst::headless::add_window_or_headless_plugins(&mut app, Duration::from_millis(50));
    app.add_plugins(NlstPlugin).add_systems(Startup, stage);
    if windowed {
        app.add_plugins(NlstInspectorPlugin);
    }
    (app, windowed)
}

/// Runs `app` seen from `eye`: in its window, or headless for `frames`
/// updates, writing the updates listed in `saved` to `out/<name>/`.
pub fn run(mut app: App, windowed: bool, name: &str, eye: Transform, frames: usize, saved: &[usize]) {
    if windowed {
        app.add_systems(Startup, move |mut commands: Commands| {
            commands.spawn((Camera3d::default(), bevy::camera::Hdr, eye));
        });
        app.run();
        return;
    }
    let trace = std::env::var_os("NLST_EXAMPLE_TRACE").is_some();
    // Each object's GPU figures, printed at the end.
    app.world_mut().resource_mut::<NlstSettings>().object_stats |= trace;
    app.finish();
    app.cleanup();
    let target = Image::new_target_texture(SIZE, SIZE, TextureFormat::Rgba8UnormSrgb, None);
    let image = app.world_mut().resource_mut::<Assets<Image>>().add(target);
    app.world_mut().spawn((Camera3d::default(), bevy::camera::Hdr, RenderTarget::Image(image.clone().into()), eye));
    let dir = std::path::Path::new("out").join(name);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("cannot create {}: {e}", dir.display()));
    let start = std::time::Instant::now();
    println!("{name}: no display, so {} headless frames into {}", saved.len(), dir.display());
    println!("{name}: building hulls and compiling pipelines (a software renderer takes a while) ...");
    for frame in 0..frames {
        if saved.contains(&frame) {
            let path = dir.join(format!("frame_{frame:03}.png"));
            match bevy_nlst::headless::save_frame(&mut app, &image, &path) {
                Ok(()) => println!("{name}: wrote {} ({:.0} s)", path.display(), start.elapsed().as_secs_f64()),
                Err(e) => eprintln!("{name}: {e}"),
            }
        } else {
            let t = std::time::Instant::now();
            app.update();
            if trace {
                let d = app.world().resource::<NlstDiagnostics>();
                println!(
                    "{name}: update {frame}: {:.2} s; hulls rebuilt {}, re-posed {}; traces {} ({} specialised, {} \
                     rasterised starts); render CPU {:.1} ms",
                    t.elapsed().as_secs_f64(),
                    d.hulls_rebuilt,
                    d.stacks_updated,
                    d.traces,
                    d.specialised_traces,
                    d.rasterised_traces,
                    d.render_cpu_ms
                );
            }
        }
    }
    let d = app.world().resource::<NlstDiagnostics>();
    println!("{name}: last frame's plugin CPU time {:.2} ms ({} object traces)", d.cpu_ms(), d.traces);
    let mut stats = app.world_mut().query::<(Entity, &NlstObjectStats)>();
    for (entity, s) in stats.iter(app.world()) {
        let per_pixel = |n: u64| n as f64 / s.pixels.max(1) as f64;
        println!(
            "{name}: object {entity}: {} pixels ({} hit), {:.1} SDF and {:.1} Jacobian evaluations per pixel",
            s.pixels,
            s.hit_pixels,
            per_pixel(s.sdf_evaluations),
            per_pixel(s.jacobian_evaluations)
        );
    }
}

/// A floor and a sun, as the other examples light their objects.
fn stage(mut commands: Commands, mut meshes: ResMut<Assets<Mesh>>, mut materials: ResMut<Assets<StandardMaterial>>) {
    commands.spawn((
        Mesh3d(meshes.add(Plane3d::default().mesh().size(8.0, 8.0))),
        MeshMaterial3d(materials.add(Color::srgb(0.5, 0.52, 0.58))),
    ));
    commands.spawn((
        DirectionalLight { illuminance: 8_000.0, shadow_maps_enabled: true, ..default() },
        Transform::from_xyz(2.0, 4.0, 2.0).looking_at(Vec3::ZERO, Vec3::Y),
    ));
}

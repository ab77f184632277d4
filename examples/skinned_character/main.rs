//! An SDF character animated by a glTF skeleton: on the left Bevy's skinned
//! triangle mesh of `assets/character/worm.gltf`, on the right the same
//! character's SDF body bound to that skeleton by [`SdfSkin`], its weights
//! baked from the mesh's vertex weights, drawn by non-linear sphere tracing.
//!
//! With the `window` feature and a display it opens a window; otherwise it
//! writes frames at four animation times to `out/skinned_character/`:
//!
//! ```sh
//! cargo run --features window --example skinned_character
//! ```

mod character;

use std::time::Duration;

use bevy::camera::RenderTarget;
use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use bevy_nlst::prelude::*;

const SIZE: u32 = 512;
/// Headless: frames written, each after this much animation time.
const FRAMES: u32 = 4;
const STEP: Duration = Duration::from_millis(125);

/// An HDR camera: its tonemapping is a pass over the whole image, meshes and
/// SDF objects alike (an LDR camera would work as well: the composite then
/// tonemaps in its shader as the meshes do).
fn camera() -> impl Bundle {
    (
        Camera3d::default(),
        bevy::camera::Hdr,
        Transform::from_xyz(0.0, 1.8, 5.5).looking_at(Vec3::new(0.0, 1.3, 0.0), Vec3::Y),
    )
}

fn main() {
    let mut app = App::new();
    let windowed = bevy_nlst::headless::add_window_or_headless_plugins(&mut app, STEP);
    app.add_plugins(NlstPlugin).add_systems(Startup, character::setup);
    if windowed {
        app.add_systems(Startup, |mut commands: Commands| {
            commands.spawn(camera());
        });
        app.run();
    } else {
        run_headless(app);
    }
}

fn run_headless(mut app: App) {
    app.finish();
    app.cleanup();
    let target = Image::new_target_texture(SIZE, SIZE, TextureFormat::Rgba8UnormSrgb, None);
    let image = app.world_mut().resource_mut::<Assets<Image>>().add(target);
    app.world_mut().spawn((camera(), RenderTarget::Image(image.clone().into())));
    // Until the glTF scene and the SDF asset have loaded, the skin is bound,
    // the hull built (a new shape is meshed off the main thread) and a
    // rendered frame has traced it with no pipeline left compiling.
    let mut ready = false;
    for _ in 0..400 {
        app.update();
        let bound = app.world_mut().query::<&SdfSkin>().iter(app.world()).count() > 0;
        let built = app.world_mut().query::<&ComputedSdfHull>().iter(app.world()).any(|h| h.generation() > 0);
        let d = app.world().resource::<NlstDiagnostics>();
        if bound && built && d.traces > 0 && d.pipelines_compiling == 0 {
            ready = true;
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    if !ready {
        eprintln!("skinned_character: the character did not load (run it with `cargo run`, from the repository)");
        std::process::exit(1);
    }
    let dir = std::path::Path::new("out/skinned_character");
    std::fs::create_dir_all(dir).expect("out/skinned_character");
    for frame in 0..FRAMES {
        let path = dir.join(format!("frame_{frame:02}.png"));
        bevy_nlst::headless::save_frame(&mut app, &image, &path).unwrap_or_else(|e| panic!("{e}"));
        println!("wrote {}", path.display());
    }
    println!("skinned_character: {FRAMES} headless frames ({SIZE}x{SIZE}) in {}", dir.display());
}

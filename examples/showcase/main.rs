//! Deformed SDF objects among ordinary meshes: a twisting column, a grabbed
//! blob (loaded from `assets/shapes/blob.sdf.ron`) and a bending worm, lit by
//! the scene's lights, seen by an orbiting camera.
//!
//! With a display it opens a window. Otherwise it renders frames headless and
//! writes them to `out/showcase/` (it prints the paths and its progress):
//!
//! ```sh
//! ./x showcase                    # installs the software Vulkan driver where none is
//! cargo run --example showcase    # the same, once a Vulkan driver is there
//! ```

use std::time::Duration;

use bevy::prelude::*;
use bevy_nlst::prelude::*;

/// Frames written when headless, and their size.
const FRAMES: u32 = 4;
const SIZE: u32 = 512;

mod scene;

use scene::{Orbit, animate, orbit, setup};

fn main() {
    require_gpu_adapter();
    let mut app = App::new();
    // Headless, each frame advances the animation by a fixed step.
    let windowed = bevy_nlst::headless::add_window_or_headless_plugins(&mut app, Duration::from_millis(250));
    app.add_plugins(NlstPlugin).add_systems(Startup, setup).add_systems(Update, (animate, orbit));
    if windowed {
        app.add_systems(Startup, |mut commands: Commands| {
            commands.spawn((Camera3d::default(), bevy::camera::Hdr, Orbit, Transform::default()));
        });
        app.run();
    } else {
        run_headless(app);
    }
}

/// Renders `FRAMES` frames into an image and writes each to a PNG.
fn run_headless(mut app: App) {
    let image = scene::headless_camera(&mut app, SIZE);
    let dir = std::path::Path::new("out/showcase");
    std::fs::create_dir_all(dir).expect("out/showcase");
    let start = std::time::Instant::now();
    println!("showcase: building hulls and compiling pipelines (a software renderer takes a while) ...");
    scene::wait_for_hulls(&mut app);
    for frame in 0..FRAMES {
        println!("showcase: rendering frame {} of {FRAMES} ...", frame + 1);
        let path = dir.join(format!("frame_{frame:02}.png"));
        bevy_nlst::headless::save_frame(&mut app, &image, &path).unwrap_or_else(|e| panic!("{e}"));
        println!("wrote {} ({:.0} s)", path.display(), start.elapsed().as_secs_f64());
    }
    println!("showcase: {FRAMES} headless frames ({SIZE}x{SIZE}) in {}", dir.display());
}

/// Stops with what to install where no adapter exists (Bevy would panic with
/// "Unable to find a GPU!" after the build).
fn require_gpu_adapter() {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
    match futures_lite::future::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default())) {
        Ok(adapter) => println!("showcase: rendering on {}", adapter.get_info().name),
        Err(e) => {
            eprintln!(
                "showcase: no GPU adapter ({e}). Install a Vulkan driver: on Debian or Ubuntu without a GPU, \
                 `./x setup` installs the software one (mesa-vulkan-drivers), or run `./x showcase`."
            );
            std::process::exit(1);
        }
    }
}

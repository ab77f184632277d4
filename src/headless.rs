//! Rendering without a window: for tests, benchmarks and servers.

use bevy::app::PluginGroupBuilder;
use bevy::prelude::*;
use bevy::render::RenderPlugin;
use bevy::window::ExitCondition;

/// Bevy's [`DefaultPlugins`] set up to render without a window: no primary
/// window, the app never exits by itself, and pipelines compile synchronously
/// so the first rendered frame is complete. Render into an `Image` target and
/// drive the app with `update()` (after `finish()` and `cleanup()`).
pub fn headless_default_plugins() -> PluginGroupBuilder {
    let window = WindowPlugin {
        primary_window: None,
        exit_condition: ExitCondition::DontExit,
        close_when_requested: false,
        ..default()
    };
    let plugins =
        DefaultPlugins.build().set(window).set(RenderPlugin { synchronous_pipeline_compilation: true, ..default() });
    // Winit needs a display even for an app without windows.
    #[cfg(feature = "window")]
    let plugins = plugins.disable::<bevy::winit::WinitPlugin>();
    plugins
}

/// Updates `app` until no SDF object waits for its shape's hulls (shapes new
/// to the scene are meshed off the main thread, see
/// [`crate::settings::NlstSettings::build_hulls_in_background`]), for at
/// most `timeout`, a millisecond's sleep between updates for the pool's
/// threads. Whether none waits.
pub fn wait_for_hulls(app: &mut App, timeout: std::time::Duration) -> bool {
    let start = std::time::Instant::now();
    let waiting = |app: &App| {
        app.world()
            .get_resource::<crate::NlstDiagnostics>()
            .is_some_and(|d| d.objects_waiting > 0 || d.shapes_meshing > 0)
    };
    while waiting(app) {
        if start.elapsed() > timeout {
            return false;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
        app.update();
    }
    true
}

/// Takes a screenshot of the render target `image`: updates the app until no
/// SDF object waits for its shape's hulls ([`wait_for_hulls`], at most a
/// minute), then until the screenshot arrives (at most `max_updates` times;
/// rendering is pipelined, so it comes a frame or two after the request).
/// `None` if it did not.
pub fn capture(app: &mut App, image: &Handle<Image>, max_updates: usize) -> Option<Image> {
    if !wait_for_hulls(app, std::time::Duration::from_secs(60)) {
        warn!("SDF objects still wait for their hulls after a minute; capturing without them");
    }
    use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured};
    let slot: std::sync::Arc<std::sync::Mutex<Option<Image>>> = Default::default();
    let sink = slot.clone();
    app.world_mut().spawn(Screenshot::image(image.clone())).observe(move |captured: On<ScreenshotCaptured>| {
        *sink.lock().unwrap_or_else(|e| e.into_inner()) = Some(captured.image.clone());
    });
    for _ in 0..max_updates {
        app.update();
        if let Some(image) = slot.lock().unwrap_or_else(|e| e.into_inner()).take() {
            return Some(image);
        }
    }
    None
}

/// [`capture`]s `image` and writes it to `path` as an 8-bit RGBA PNG.
pub fn save_frame(app: &mut App, image: &Handle<Image>, path: &std::path::Path) -> Result<(), String> {
    let shot =
        capture(app, image, 100).ok_or_else(|| format!("{}: no screenshot after 100 updates", path.display()))?;
    let rgba = shot.try_into_dynamic().map_err(|e| format!("{}: {e}", path.display()))?.to_rgba8();
    rgba.save(path).map_err(|e| format!("{}: {e}", path.display()))
}

/// For programs that open a window where they can and render headless frames
/// elsewhere (the examples): with the `window` feature and a display, adds
/// `DefaultPlugins` and returns `true`; otherwise adds
/// [`headless_default_plugins`], makes each update advance time by `step`, and
/// returns `false`.
pub fn add_window_or_headless_plugins(app: &mut App, step: std::time::Duration) -> bool {
    let windowed = cfg!(feature = "window")
        && (std::env::var_os("DISPLAY").is_some() || std::env::var_os("WAYLAND_DISPLAY").is_some());
    if windowed {
        app.add_plugins(DefaultPlugins);
    } else {
        app.add_plugins(headless_default_plugins())
            .insert_resource(bevy::time::TimeUpdateStrategy::ManualDuration(step));
    }
    windowed
}

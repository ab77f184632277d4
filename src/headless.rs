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

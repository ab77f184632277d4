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
    DefaultPlugins
        .build()
        .set(WindowPlugin {
            primary_window: None,
            exit_condition: ExitCondition::DontExit,
            close_when_requested: false,
            ..default()
        })
        .set(RenderPlugin { synchronous_pipeline_compilation: true, ..default() })
}

//! Many SDF objects at once: a grid of blobs (8×8 by default; `--side N`
//! for N×N), each pulled by its own animated grab effector. Only the
//! effectors' poses change, so each frame's CPU work is re-encoding the
//! layers (the GPU re-deforms the hulls); the figures printed at the end
//! say what a frame cost.
//!
//! ```sh
//! cargo run --example many_objects
//! cargo run --example many_objects -- --side 12
//! ```

// Only its `number` is used here.
#[allow(dead_code)]
#[path = "support/args.rs"]
mod args;
#[path = "support/window_or_frames.rs"]
mod window_or_frames;

use bevy::prelude::*;
use bevy_nlst::prelude::*;

/// A blob's place in the wave.
#[derive(Component)]
struct Phase(f32);

/// Blobs per side of the grid.
#[derive(Resource)]
struct Side(usize);

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let side = args::number(&args, "--side", 8).clamp(1, 64);
    let (mut app, windowed) = window_or_frames::app();
    app.insert_resource(Side(side)).add_systems(Startup, setup).add_systems(Update, animate);
    let reach = side as f32 * 0.5;
    let eye = Transform::from_xyz(0.0, reach * 1.1 + 1.0, reach * 1.5 + 1.0).looking_at(Vec3::ZERO, Vec3::Y);
    window_or_frames::run(app, windowed, "many_objects", eye, 40, &[8, 32]);
}

fn setup(mut commands: Commands, side: Res<Side>, mut sdfs: ResMut<Assets<Sdf>>) {
    // One asset shared by every blob: one hull topology, one tracer.
    let blob = sdfs.add(Sdf::new(SdfNode::sphere(0.2).smooth_union(SdfNode::torus(0.2, 0.06), 0.05)).expect("valid"));
    let n = side.0;
    for i in 0..n {
        for j in 0..n {
            let at = Vec3::new(i as f32 - (n - 1) as f32 * 0.5, 0.3, j as f32 - (n - 1) as f32 * 0.5) * 0.6;
            let hue = 360.0 * (i * n + j) as f32 / (n * n) as f32;
            let material = SdfMaterial { base_color: Color::hsl(hue, 0.6, 0.55), ..default() };
            let shape = commands.spawn((SdfShape(blob.clone()), material, Transform::from_translation(at))).id();
            let grab = KelvinletEffector { radius: 0.18, steps: 2, ..default() };
            let phase = Phase((i + 2 * j) as f32 * 0.4);
            commands.spawn((grab, Transform::from_xyz(0.0, 0.2, 0.0), phase, DeformerOf(shape), ChildOf(shape)));
        }
    }
}

fn animate(time: Res<Time>, mut grabs: Query<(&KelvinletEffector, &Phase, &mut Transform)>) {
    let t = time.elapsed_secs();
    for (effector, phase, mut transform) in &mut grabs {
        if let Some(rest) = effector.rest {
            let s = 3.0 * t + phase.0;
            transform.translation = rest.translation + Vec3::new(0.08 * s.cos(), 0.12 * s.sin().abs(), 0.08 * s.sin());
        }
    }
}

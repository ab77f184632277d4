//! A lattice whose control points are entities: a `LatticeCage` on a
//! column, its 3×3×3 `LatticePoint` children moved by their `Transform`s.
//! The top ring sways and the middle ring breathes in and out; the cage is
//! drawn with gizmos.
//!
//! ```sh
//! cargo run --example lattice
//! ```

#[path = "support/window_or_frames.rs"]
mod window_or_frames;

use bevy::prelude::*;
use bevy_nlst::prelude::*;

fn main() {
    let (mut app, windowed) = window_or_frames::app();
    if !app.is_plugin_added::<NlstGizmosPlugin>() {
        app.add_plugins(NlstGizmosPlugin);
    }
    app.add_systems(Startup, setup).add_systems(Update, animate);
    let eye = Transform::from_xyz(1.6, 1.6, 3.2).looking_at(Vec3::new(0.0, 0.9, 0.0), Vec3::Y);
    // Fewer headless frames than the others: on lavapipe a lattice's frame
    // costs many seconds (see the README's examples).
    window_or_frames::run(app, windowed, "lattice", eye, 10, &[4, 9]);
}

/// The cage, so the animation finds its points' rest positions.
#[derive(Component)]
struct Cage(LatticeCage);

fn setup(mut commands: Commands, mut sdfs: ResMut<Assets<Sdf>>) {
    let half = Vec3::new(0.35, 0.8, 0.35);
    let shape = sdfs.add(Sdf::new(SdfNode::rounded_box(half.as_dvec3(), 0.08)).expect("a valid box"));
    let material = SdfMaterial { base_color: Color::srgb(0.75, 0.7, 0.3), ..default() };
    let column = commands.spawn((SdfShape(shape), material, Transform::from_xyz(0.0, 0.9, 0.0))).id();
    // Slightly larger than the column, so every surface point is inside.
    let cage = LatticeCage { min: -half - 0.1, max: half + 0.1, resolution: UVec3::splat(3) };
    let (cage_entity, _) = cage.spawn(&mut commands, column);
    commands.entity(cage_entity).insert((Cage(cage), Name::new("cage")));
}

fn animate(time: Res<Time>, cages: Query<(&Cage, &Children)>, mut points: Query<(&LatticePoint, &mut Transform)>) {
    let t = time.elapsed_secs();
    for (Cage(cage), children) in &cages {
        for &child in children {
            let Ok((point, mut transform)) = points.get_mut(child) else { continue };
            let rest = cage.rest_point(point.0);
            let offset = match point.0.y {
                2 => Vec3::new(0.45 * (3.5 * t).sin(), 0.0, 0.25 * (2.5 * t).sin()),
                1 => Vec3::new(rest.x, 0.0, rest.z) * 0.5 * (4.0 * t).sin(),
                _ => Vec3::ZERO,
            };
            transform.translation = rest + offset;
        }
    }
}

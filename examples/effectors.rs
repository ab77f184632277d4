//! Kelvinlet effectors as entities: a grab and a twist, each a child of its
//! shape, moved only through its `Transform`. The grab circles over the
//! sphere's top, pulling the surface along; the twist turns back and forth
//! about the bar's axis. Every parameter is a Bevy type (`Vec3`, `Quat`,
//! `f32`); with a display, the inspector shows and edits them.
//!
//! ```sh
//! cargo run --example effectors
//! ```

#[path = "support/window_or_frames.rs"]
mod window_or_frames;

use bevy::prelude::*;
use bevy_nlst::prelude::*;

/// An effector's motion: where it rests, and what the time does to it.
#[derive(Component)]
enum Motion {
    /// Circles its rest point at this radius.
    Circle(f32),
    /// Turns about its local Y by up to this angle.
    Rock(f32),
}

fn main() {
    let (mut app, windowed) = window_or_frames::app();
    app.add_systems(Startup, setup).add_systems(Update, animate);
    let eye = Transform::from_xyz(0.0, 1.6, 4.4).looking_at(Vec3::new(0.0, 0.75, 0.0), Vec3::Y);
    window_or_frames::run(app, windowed, "effectors", eye, 40, &[8, 20, 32]);
}

fn setup(mut commands: Commands, mut sdfs: ResMut<Assets<Sdf>>) {
    let ball = sdfs.add(Sdf::new(SdfNode::sphere(0.5)).expect("a valid sphere"));
    let bar = sdfs.add(Sdf::new(SdfNode::rounded_box(Vec3::new(0.25, 0.7, 0.25).as_dvec3(), 0.05)).expect("valid"));
    let orange = SdfMaterial { base_color: Color::srgb(0.9, 0.5, 0.25), ..default() };
    let teal = SdfMaterial { base_color: Color::srgb(0.2, 0.65, 0.7), ..default() };
    let sphere = commands.spawn((SdfShape(ball), orange, Transform::from_xyz(-0.8, 0.7, 0.0), Name::new("ball"))).id();
    // A grab: rests on the top of the ball; its translation since then pulls.
    commands.spawn((
        KelvinletEffector { radius: 0.3, steps: 4, ..default() },
        Transform::from_xyz(0.0, 0.5, 0.0),
        Motion::Circle(0.2),
        DeformerOf(sphere),
        ChildOf(sphere),
        Name::new("grab"),
    ));
    let column = commands.spawn((SdfShape(bar), teal, Transform::from_xyz(0.8, 0.8, 0.0), Name::new("bar"))).id();
    // A twist: rests at the bar's middle; its rotation since then twists.
    commands.spawn((
        KelvinletEffector { brush: EffectorBrush::Twist, radius: 0.4, steps: 4, ..default() },
        Transform::from_xyz(0.0, 0.35, 0.0),
        Motion::Rock(1.2),
        DeformerOf(column),
        ChildOf(column),
        Name::new("twist"),
    ));
}

fn animate(time: Res<Time>, mut effectors: Query<(&Motion, &mut Transform, &KelvinletEffector)>) {
    let t = time.elapsed_secs();
    for (motion, mut transform, effector) in &mut effectors {
        let Some(rest) = effector.rest else { continue };
        match *motion {
            Motion::Circle(r) => {
                transform.translation = rest.translation + Vec3::new(r * (2.0 * t).cos(), 0.2, r * (2.0 * t).sin());
            }
            Motion::Rock(angle) => transform.rotation = rest.rotation * Quat::from_rotation_y(angle * (1.5 * t).sin()),
        }
    }
}

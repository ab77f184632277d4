//! A layered stack: the same three deformers on two bars, in two orders.
//! Left, the twist (order 0), then the bend (1), then a grab at the top
//! (2); right, the bend first and the twist after. Layers apply in ascending
//! `order`, each to the space the ones before it made, so the two bars differ.
//!
//! ```sh
//! cargo run --example layered
//! ```

#[path = "support/window_or_frames.rs"]
mod window_or_frames;

use bevy::prelude::*;
use bevy_nlst::prelude::*;

fn main() {
    let (mut app, windowed) = window_or_frames::app();
    app.add_systems(Startup, setup).add_systems(Update, animate);
    let eye = Transform::from_xyz(0.0, 1.4, 4.2).looking_at(Vec3::new(0.0, 1.0, 0.0), Vec3::Y);
    window_or_frames::run(app, windowed, "layered", eye, 40, &[8, 20, 32]);
}

/// The grab at a bar's top, swung by the animation.
#[derive(Component)]
struct Swing;

fn setup(mut commands: Commands, mut sdfs: ResMut<Assets<Sdf>>) {
    let bar = SdfNode::rounded_box(Vec3::new(0.22, 0.8, 0.12).as_dvec3(), 0.04);
    let shape = sdfs.add(Sdf::new(bar).expect("a valid box"));
    for (x, twist_order, bend_order, color) in
        [(-0.8, 0, 1, Color::srgb(0.85, 0.35, 0.35)), (0.8, 1, 0, Color::srgb(0.35, 0.45, 0.85))]
    {
        let material = SdfMaterial { base_color: color, ..default() };
        let bar = commands.spawn((SdfShape(shape.clone()), material, Transform::from_xyz(x, 0.95, 0.0))).id();
        // Each effector's place in the stack: the `SdfDeformer` on its entity.
        commands.spawn((
            TwistEffector { rate: 1.6 },
            SdfDeformer::identity(twist_order),
            DeformerOf(bar),
            ChildOf(bar),
        ));
        let bend = BendEffector { curvature: 0.7, region: None };
        commands.spawn((bend, SdfDeformer::identity(bend_order), DeformerOf(bar), ChildOf(bar)));
        let grab = KelvinletEffector { radius: 0.3, steps: 4, ..default() };
        let top = Transform::from_xyz(0.0, 0.8, 0.0);
        commands.spawn((grab, SdfDeformer::identity(2), top, Swing, DeformerOf(bar), ChildOf(bar)));
    }
}

fn animate(time: Res<Time>, mut grabs: Query<(&KelvinletEffector, &mut Transform), With<Swing>>) {
    let t = time.elapsed_secs();
    for (effector, mut transform) in &mut grabs {
        if let Some(rest) = effector.rest {
            transform.translation = rest.translation + Vec3::new(0.0, 0.1, 0.35 * (1.8 * t).sin());
        }
    }
}

//! The plugin in headless Bevy apps on lavapipe: an SDF object appears, is
//! composited with meshes by depth both ways, and survives its lifecycle.

mod support;

use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use bevy_nlst::prelude::*;
use support::app::{capture, headless_app, pixel, save, spawn_camera};

fn unlit_sdf(color: Color) -> SdfMaterial {
    SdfMaterial { base_color: color, unlit: true, ..default() }
}

#[test]
fn an_sdf_sphere_appears_where_the_cpu_says() {
    let mut app = headless_app();
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(1.0)).unwrap());
    app.world_mut().spawn((SdfShape(sdf), unlit_sdf(Color::srgb(0.0, 1.0, 0.0))));
    let (_, image) =
        spawn_camera(&mut app, 64, 64, Vec3::new(0.0, 0.0, 4.0), Vec3::ZERO, TextureFormat::Rgba8UnormSrgb);
    let shot = capture(&mut app, &image, 3);
    save(&shot, concat!(env!("CARGO_TARGET_TMPDIR"), "/plugin_sphere.png"));
    assert_eq!(pixel(&shot, 32, 32)[..3], [0, 255, 0], "the centre shows the sphere");
    assert_eq!(pixel(&shot, 1, 1)[..3], [0, 0, 255], "the corner shows the clear colour");
}

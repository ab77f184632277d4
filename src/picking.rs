//! A `bevy_picking` backend for SDF objects (feature `picking`): each
//! pointer's ray from each camera is cast against the deformed shapes by
//! [`SdfRayCast`], with the camera's pixel angle as the tolerance, so a
//! pointer hits an object where the image shows its surface; SDF objects
//! then get `Pointer<Over>`, `Pointer<Click>`, `Pointer<Drag>` and the rest
//! as meshes do. Respects `Pickable` and the camera's `RenderLayers`.

use bevy::camera::visibility::RenderLayers;
use bevy::picking::Pickable;
use bevy::picking::PickingSystems;
use bevy::picking::backend::ray::RayMap;
use bevy::picking::backend::{HitData, PointerHits};
use bevy::prelude::*;

use crate::components::SdfShape;
use crate::ray_cast::{SdfRayCast, SdfRayCastSettings};

/// Adds the SDF picking backend. Needs Bevy's picking (`DefaultPlugins`
/// has it when Bevy's `bevy_picking` feature is on).
#[derive(Default)]
pub struct NlstPickingPlugin;

impl Plugin for NlstPickingPlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(PreUpdate, update_hits.in_set(PickingSystems::Backend));
    }
}

/// Per ray of the picking [`RayMap`]: the nearest SDF object it meets.
pub fn update_hits(
    ray_map: Res<RayMap>,
    cameras: Query<(&Camera, &Projection, Option<&RenderLayers>)>,
    shapes: Query<(Option<&Pickable>, Option<&RenderLayers>), With<SdfShape>>,
    mut ray_cast: SdfRayCast,
    mut hits: MessageWriter<PointerHits>,
) {
    for (&ray_id, &ray) in ray_map.iter() {
        let Ok((camera, projection, camera_layers)) = cameras.get(ray_id.camera) else { continue };
        let camera_layers = camera_layers.cloned().unwrap_or_default();
        let filter = |entity: Entity| {
            shapes.get(entity).is_ok_and(|(pickable, layers)| {
                pickable.is_none_or(|p| p.is_hoverable)
                    && camera_layers.intersects(&layers.cloned().unwrap_or_default())
            })
        };
        let settings =
            SdfRayCastSettings { angular_tolerance: pixel_angle(camera, projection), filter: &filter, ..default() };
        if let Some((entity, hit)) = ray_cast.cast_ray(ray, &settings) {
            let data = HitData::new(ray_id.camera, hit.distance, Some(hit.point), Some(hit.normal));
            hits.write(PointerHits::new(ray_id.pointer, vec![(entity, data)], camera.order as f32));
        }
    }
}

/// The angle one pixel of `camera` spans (a perspective camera's vertical
/// field of view over its height; 0, the tightest test, where unknown).
fn pixel_angle(camera: &Camera, projection: &Projection) -> f32 {
    let height = camera.physical_viewport_size().map_or(0, |s| s.y);
    match projection {
        Projection::Perspective(p) if height > 0 => p.fov / height as f32,
        _ => 0.0,
    }
}

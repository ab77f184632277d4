//! Main world to render world: each drawable object's encoding and stack
//! (shared, not copied), placement and material; the lights; the settings.

use std::any::TypeId;
use std::collections::HashMap;
use std::sync::Arc;

use bevy::camera::visibility::{RenderLayers, VisibleEntities};

use bevy::light::{DirectionalLight, GlobalAmbientLight, NotShadowCaster, PointLight, SpotLight};
use bevy::math::Affine3A;
use bevy::prelude::*;
use bevy::render::Extract;
use nlst::gpu::{GpuObject, GpuStack};

use super::CompositeLight;
use crate::components::{ComputedSdfHull, SdfMaterial, SdfShape};
use crate::settings::NlstSettings;

/// Lights the composite takes, at most.
pub(crate) const MAX_LIGHTS: usize = 8;

pub(crate) struct ExtractedObject {
    pub entity: Entity,
    /// Changes when `gpu` is new (new hull triangles).
    pub generation: u64,
    /// Changes when `stack` is new (new deformer parameters).
    pub stack_generation: u64,
    pub gpu: Arc<GpuObject>,
    pub stack: Arc<GpuStack>,
    pub world_from_object: Affine3A,
    pub object_size: f32,
    pub material: SdfMaterial,
    /// Traced into shadow maps (it has no `NotShadowCaster`).
    pub casts_shadows: bool,
    /// Its render layers: the lights whose shadow maps it is traced into share one.
    pub layers: RenderLayers,
}

#[derive(Resource, Default)]
pub(crate) struct ExtractedSdfObjects {
    pub objects: Vec<ExtractedObject>,
    /// Per camera (main-world entity), the SDF objects it sees, sorted: Bevy's
    /// visibility (render layers, frustum against the objects' `Aabb`).
    pub visible: HashMap<Entity, Vec<Entity>>,
    pub settings: NlstSettings,
    pub lights: Vec<CompositeLight>,
    pub ambient: Vec4,
}

type DrawnShape<'a> = (
    Entity,
    &'a ComputedSdfHull,
    &'a SdfMaterial,
    &'a GlobalTransform,
    (&'a InheritedVisibility, &'a ViewVisibility),
    (Has<NotShadowCaster>, Option<&'a RenderLayers>),
);

#[allow(clippy::too_many_arguments)]
pub(crate) fn extract_sdf_objects(
    mut out: ResMut<ExtractedSdfObjects>,
    shapes: Extract<Query<DrawnShape>>,
    settings: Extract<Option<Res<NlstSettings>>>,
    directional: Extract<Query<(&DirectionalLight, &GlobalTransform, &InheritedVisibility)>>,
    point: Extract<Query<(&PointLight, &GlobalTransform, &InheritedVisibility)>>,
    ambient: Extract<Option<Res<GlobalAmbientLight>>>,
    cameras: Extract<Query<(Entity, &VisibleEntities), With<Camera>>>,
    spot: Extract<Query<&SpotLight>>,
    time: Res<super::timing::RenderCpuTime>,
) {
    time.next_frame();
    let _timed = time.scope();
    out.objects.clear();
    // Objects no camera sees may still cast a shadow into view.
    let shadows = settings.as_deref().is_none_or(|s| s.cast_shadows)
        && (directional.iter().any(|(l, ..)| l.shadow_maps_enabled)
            || point.iter().any(|(l, ..)| l.shadow_maps_enabled)
            || spot.iter().any(|l| l.shadow_maps_enabled));
    for (entity, hull, material, transform, (shown, seen), (not_caster, layers)) in &shapes {
        let Some(state) = hull.state.as_ref() else { continue };
        let Some(gpu) = state.gpu.as_ref() else { continue };
        // Hidden, or seen by no camera (outside every view and its layers)
        // and casting no shadow that a camera might see.
        if !shown.get() || (!seen.get() && (not_caster || !shadows)) {
            continue;
        }
        out.objects.push(ExtractedObject {
            entity,
            generation: state.generation,
            stack_generation: state.stack_generation,
            gpu: gpu.clone(),
            stack: state.stack.clone(),
            world_from_object: transform.affine(),
            object_size: state.object_size,
            material: material.clone(),
            casts_shadows: !not_caster,
            layers: layers.cloned().unwrap_or_default(),
        });
    }
    for seen in out.visible.values_mut() {
        seen.clear();
    }
    for (camera, entities) in &cameras {
        let seen = out.visible.entry(camera).or_default();
        seen.extend_from_slice(entities.get(TypeId::of::<SdfShape>()));
        seen.sort_unstable();
    }
    out.visible.retain(|camera, _| cameras.contains(*camera));
    out.settings = settings.as_deref().cloned().unwrap_or_default();
    out.lights.clear();
    for (light, transform, visible) in &directional {
        if visible.get() && out.lights.len() < MAX_LIGHTS {
            let c = light.color.to_linear();
            out.lights.push(CompositeLight {
                vector: (-transform.forward().as_vec3()).extend(0.0),
                color: Vec4::new(c.red, c.green, c.blue, 0.0) * light.illuminance,
            });
        }
    }
    for (light, transform, visible) in &point {
        if visible.get() && out.lights.len() < MAX_LIGHTS {
            let c = light.color.to_linear();
            // Lumens to candela: an isotropic source spreads over 4π steradians.
            let candela = light.intensity / (4.0 * std::f32::consts::PI);
            let color = Vec3::new(c.red, c.green, c.blue) * candela;
            out.lights.push(CompositeLight {
                vector: transform.translation().extend(1.0),
                color: color.extend(light.range.max(1e-3)),
            });
        }
    }
    out.ambient = ambient.as_deref().map_or(Vec4::ZERO, |a| {
        let c = a.color.to_linear();
        Vec4::new(c.red, c.green, c.blue, 1.0) * a.brightness
    });
}

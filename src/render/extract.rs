//! Main world to render world: each drawable object's encoding and stack
//! (shared, not copied), placement, material and shadow flags; which
//! objects each camera sees; the settings.

use bevy::ecs::entity::EntityHashMap;
use std::any::TypeId;
use std::sync::Arc;

use bevy::camera::primitives::Aabb;
use bevy::camera::visibility::{RenderLayers, VisibleEntities};

use bevy::light::{DirectionalLight, NotShadowCaster, NotShadowReceiver, PointLight, SpotLight};
use bevy::math::Affine3A;
use bevy::prelude::*;
use bevy::render::Extract;
use nlst::gpu::{GpuObject, GpuStack};

use crate::components::{ComputedSdfHull, SdfMaterial, SdfShape};
use crate::settings::NlstSettings;

pub(crate) struct ExtractedObject {
    pub entity: Entity,
    /// Changes when `gpu` is new (new hull triangles).
    pub generation: u64,
    /// Changes when `stack` is new (new deformer parameters).
    pub stack_generation: u64,
    /// Changes when `stack`'s fixed floats (`GpuStack::fixed`) may have.
    pub fixed_generation: u64,
    pub gpu: Arc<GpuObject>,
    pub stack: Arc<GpuStack>,
    pub world_from_object: Affine3A,
    pub object_size: f32,
    pub material: SdfMaterial,
    /// Traced into shadow maps (it has no `NotShadowCaster`).
    pub casts_shadows: bool,
    /// Darkened by shadow maps (it has no `NotShadowReceiver`).
    pub receives_shadows: bool,
    /// Its render layers: the lights whose shadow maps it is traced into share one.
    pub layers: RenderLayers,
    /// Its culling bounds (its `Aabb`, which the hull update keeps for
    /// every pose) in the space `world_from_object` places, as centre and
    /// half extents; `None` where it has none (then no view culls it).
    pub bounds: Option<(Vec3, Vec3)>,
}

#[derive(Resource, Default)]
pub(crate) struct ExtractedSdfObjects {
    pub objects: Vec<ExtractedObject>,
    /// Per camera (main-world entity), the SDF objects it sees, sorted: Bevy's
    /// visibility (render layers, frustum against the objects' `Aabb`).
    pub visible: EntityHashMap<Vec<Entity>>,
    pub settings: NlstSettings,
}

type DrawnShape<'a> = (
    Entity,
    &'a ComputedSdfHull,
    &'a SdfMaterial,
    &'a GlobalTransform,
    (&'a InheritedVisibility, &'a ViewVisibility),
    (Has<NotShadowCaster>, Has<NotShadowReceiver>, Option<&'a RenderLayers>),
    Option<&'a Aabb>,
);

#[allow(clippy::too_many_arguments)]
pub(crate) fn extract_sdf_objects(
    mut out: ResMut<ExtractedSdfObjects>,
    shapes: Extract<Query<DrawnShape>>,
    settings: Extract<Option<Res<NlstSettings>>>,
    lights: Extract<(Query<&DirectionalLight>, Query<&PointLight>, Query<&SpotLight>)>,
    cameras: Extract<Query<(Entity, &VisibleEntities), With<Camera>>>,
    time: Res<super::timing::RenderCpuTime>,
) {
    time.next_frame();
    let _timed = time.scope();
    out.objects.clear();
    // Objects no camera sees may still cast a shadow into view.
    let (directional, point, spot) = &*lights;
    let shadows = settings.as_deref().is_none_or(|s| s.cast_shadows)
        && (directional.iter().any(|l| l.shadow_maps_enabled)
            || point.iter().any(|l| l.shadow_maps_enabled)
            || spot.iter().any(|l| l.shadow_maps_enabled));
    for (entity, hull, material, transform, (shown, seen), (not_caster, not_receiver, layers), aabb) in &shapes {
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
            fixed_generation: state.fixed_generation,
            gpu: gpu.clone(),
            stack: state.stack.clone(),
            // A rebased object's space starts at its origin (docs/design.md,
            // "Rebased objects"); f32 holds that origin exactly.
            world_from_object: transform.affine() * Affine3A::from_translation(state.origin().as_vec3()),
            object_size: state.object_size,
            material: material.clone(),
            casts_shadows: !not_caster,
            receives_shadows: !not_receiver,
            layers: layers.cloned().unwrap_or_default(),
            bounds: aabb.map(|b| (Vec3::from(b.center) - state.origin().as_vec3(), Vec3::from(b.half_extents))),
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
}

//! GPU buffers: per object only when its hull generation changes; per view the
//! output buffers (kept while the size stays) and the per-object bind groups.

use std::collections::HashMap;

use bevy::prelude::*;
use bevy::render::camera::ExtractedCamera;
use bevy::render::render_resource::*;
use bevy::render::renderer::{RenderDevice, RenderQueue};
use bevy::render::view::{ExtractedView, Msaa, ViewTarget};
use nlst::gpu::{GpuTraceParams, f32_bytes, gpu_gradient_step, trace_method, u32_bytes};

use super::extract::ExtractedSdfObjects;
use super::pipelines::{CompositeKey, CompositeUniform, NlstPipelines};
use crate::settings::NlstDebugView;

pub(crate) struct CachedObject {
    generation: u64,
    pub bind_group: BindGroup,
}

/// Uploaded objects by main-world entity.
#[derive(Resource, Default)]
pub(crate) struct GpuObjectCache(pub HashMap<Entity, CachedObject>);

pub(crate) fn prepare_objects(
    objects: Res<ExtractedSdfObjects>,
    mut cache: ResMut<GpuObjectCache>,
    device: Res<RenderDevice>,
    pipelines: Option<Res<NlstPipelines>>,
    pipeline_cache: Res<PipelineCache>,
) {
    let Some(pipelines) = pipelines else { return };
    cache.0.retain(|e, _| objects.objects.iter().any(|o| o.entity == *e));
    for o in &objects.objects {
        if cache.0.get(&o.entity).is_some_and(|c| c.generation == o.generation) {
            continue;
        }
        let buffer = |label: &str, contents: &[u8], usage| {
            device.create_buffer_with_data(&BufferInitDescriptor { label: Some(label), contents, usage })
        };
        let words = buffer("nlst_words", &u32_bytes(&o.gpu.words), BufferUsages::STORAGE);
        let floats = buffer("nlst_floats", &f32_bytes(&o.gpu.floats), BufferUsages::STORAGE);
        let layout = buffer("nlst_layout", &u32_bytes(&o.gpu.layout.to_words()), BufferUsages::UNIFORM);
        let bind_group = device.create_bind_group(
            "nlst_object",
            &pipeline_cache.get_bind_group_layout(&pipelines.object_layout),
            &BindGroupEntries::sequential((
                words.as_entire_binding(),
                floats.as_entire_binding(),
                layout.as_entire_binding(),
            )),
        );
        cache.0.insert(o.entity, CachedObject { generation: o.generation, bind_group });
    }
}

/// One object's work in one view.
pub(crate) struct ObjectPass {
    pub object: Entity,
    pub trace_bind_group: BindGroup,
    pub composite_bind_group: BindGroup,
    pub workgroups: UVec2,
}

/// What the `Core3d` pass does in a view.
#[derive(Component)]
pub(crate) struct NlstViewPasses {
    pub passes: Vec<ObjectPass>,
    pub trace_pipeline: CachedComputePipelineId,
    pub composite_pipeline: CachedRenderPipelineId,
}

/// Per view: its size and the traced-pixel buffers `(t, normal)` and
/// `(outcome, steps, SDF evals, Jacobian evals)`.
#[derive(Resource, Default)]
pub(crate) struct ViewBufferCache(HashMap<Entity, (UVec2, Buffer, Buffer)>);

/// The pixel rectangle covering `bounds` in a view, clamped to it; `None` when
/// the box is off screen. A box reaching behind the camera covers the view.
fn screen_rect(clip_from_world: &Mat4, bounds: &nlst::math::Aabb, size: UVec2) -> Option<(UVec2, UVec2)> {
    let mut lo = Vec2::splat(f32::INFINITY);
    let mut hi = Vec2::splat(f32::NEG_INFINITY);
    for c in bounds.corners() {
        let clip = *clip_from_world * c.as_vec3().extend(1.0);
        if clip.w <= 1e-6 {
            return Some((UVec2::ZERO, size));
        }
        let ndc = clip.truncate().truncate() / clip.w;
        lo = lo.min(ndc);
        hi = hi.max(ndc);
    }
    let s = size.as_vec2();
    // NDC y points up, pixel rows go down.
    let x0 = ((lo.x * 0.5 + 0.5) * s.x).floor().max(0.0);
    let x1 = ((hi.x * 0.5 + 0.5) * s.x).ceil().min(s.x);
    let y0 = ((0.5 - hi.y * 0.5) * s.y).floor().max(0.0);
    let y1 = ((0.5 - lo.y * 0.5) * s.y).ceil().min(s.y);
    (x1 > x0 && y1 > y0).then(|| (UVec2::new(x0 as u32, y0 as u32), UVec2::new((x1 - x0) as u32, (y1 - y0) as u32)))
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn prepare_views(
    mut commands: Commands,
    views: Query<(Entity, &ExtractedView, &ExtractedCamera, &ViewTarget, &Msaa)>,
    objects: Res<ExtractedSdfObjects>,
    cache: Res<GpuObjectCache>,
    mut buffers: ResMut<ViewBufferCache>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
    pipelines: Option<ResMut<NlstPipelines>>,
    pipeline_cache: Res<PipelineCache>,
    mut specializer: ResMut<SpecializedRenderPipelines<NlstPipelines>>,
) {
    let Some(mut pipelines) = pipelines else { return };
    let method = trace_method::of(objects.settings.method.core()).unwrap_or(trace_method::NLST);
    let trace_pipeline = pipelines.trace_for(method, &pipeline_cache);
    buffers.0.retain(|e, _| views.contains(*e));
    let settings = match objects.settings.trace_settings() {
        Ok(s) => s,
        Err(e) => {
            warn_once!("bevy_nlst: invalid NlstSettings ({e}); using the defaults");
            nlst::trace::TraceSettings::default()
        }
    };
    for (view_entity, view, camera, target, msaa) in &views {
        let size = UVec2::new(view.viewport.z, view.viewport.w);
        let projection = view.clip_from_view;
        // Orthographic views (clip_from_view[3][3] = 1) are not traced.
        if size.x == 0 || size.y == 0 || projection.w_axis.w == 1.0 || objects.objects.is_empty() {
            commands.entity(view_entity).remove::<NlstViewPasses>();
            continue;
        }
        let n = (size.x as u64) * (size.y as u64) * 16;
        let (_, hit, info) = buffers
            .0
            .entry(view_entity)
            .and_modify(|entry| {
                if entry.0 != size {
                    *entry = (size, output_buffer(&device, n), output_buffer(&device, n));
                }
            })
            .or_insert_with(|| (size, output_buffer(&device, n), output_buffer(&device, n)));
        let (hit, info) = (hit.clone(), info.clone());
        let world_from_view = view.world_from_view.affine();
        let forward = Vec3::from(-world_from_view.z_axis).normalize();
        let right = Vec3::from(world_from_view.x_axis).normalize();
        let up = Vec3::from(world_from_view.y_axis).normalize();
        let eye = view.world_from_view.translation();
        let tan_half_fov = 1.0 / projection.y_axis.y;
        let aspect = projection.y_axis.y / projection.x_axis.x;
        let clip_from_world = view.clip_from_world.unwrap_or(projection * view.world_from_view.to_matrix().inverse());
        let key = CompositeKey {
            format: target.main_texture_format(),
            samples: msaa.samples(),
            depth_test: objects.settings.debug_view != NlstDebugView::OnTop,
        };
        let composite_pipeline = specializer.specialize(&pipeline_cache, &pipelines, key);
        let debug = match objects.settings.debug_view {
            NlstDebugView::None | NlstDebugView::OnTop => 0,
            NlstDebugView::Normals => 1,
            NlstDebugView::Steps => 2,
            NlstDebugView::Flags => 3,
        };
        let mut passes = Vec::new();
        for o in &objects.objects {
            if !cache.0.contains_key(&o.entity) {
                continue;
            }
            let Some((origin, extent)) = screen_rect(&clip_from_world, &o.bounds, size) else { continue };
            let params = GpuTraceParams {
                eye: eye.to_array(),
                pixel_angle: 2.0 * tan_half_fov.atan() / size.y as f32,
                forward: forward.to_array(),
                tan_half_fov,
                right: right.to_array(),
                aspect,
                up: up.to_array(),
                tolerance: settings.tolerance as f32,
                size: size.to_array(),
                max_steps: settings.max_steps,
                max_substeps: settings.max_substeps,
                hit_fraction: settings.hit_fraction as f32,
                fold_det: settings.fold_det as f32,
                object_size: o.object_size,
                gradient_step: gpu_gradient_step(o.object_size as f64),
                method,
                step_factor: settings.step_factor as f32,
                origin: origin.to_array(),
                extent: extent.to_array(),
            };
            let params_buffer = device.create_buffer_with_data(&BufferInitDescriptor {
                label: Some("nlst_trace_params"),
                contents: &u32_bytes(&params.to_words()),
                usage: BufferUsages::UNIFORM,
            });
            let trace_bind_group = device.create_bind_group(
                "nlst_trace",
                &pipeline_cache.get_bind_group_layout(&pipelines.trace_layout),
                &BindGroupEntries::sequential((
                    params_buffer.as_entire_binding(),
                    hit.as_entire_binding(),
                    info.as_entire_binding(),
                )),
            );
            let m = &o.material;
            let mut lights = [super::CompositeLight::default(); super::extract::MAX_LIGHTS];
            for (slot, light) in lights.iter_mut().zip(&objects.lights) {
                *slot = *light;
            }
            let uniform = CompositeUniform {
                clip_from_world,
                eye,
                exposure: camera.exposure,
                forward,
                tan_half_fov,
                right,
                aspect,
                up,
                max_steps: settings.max_steps as f32,
                base_color: m.base_color.to_linear().to_vec4(),
                emissive: m.emissive.to_vec4(),
                ambient: objects.ambient,
                size,
                origin,
                extent,
                light_count: objects.lights.len() as u32,
                flags: (m.unlit as u32) | (debug << 8),
                roughness: m.perceptual_roughness,
                metallic: m.metallic,
                _pad0: 0.0,
                _pad1: 0.0,
                lights,
            };
            let mut composite_buffer = UniformBuffer::from(uniform);
            composite_buffer.write_buffer(&device, &queue);
            let Some(composite_binding) = composite_buffer.binding() else { continue };
            let composite_bind_group = device.create_bind_group(
                "nlst_composite",
                &pipeline_cache.get_bind_group_layout(&pipelines.composite_layout),
                &BindGroupEntries::sequential((composite_binding, hit.as_entire_binding(), info.as_entire_binding())),
            );
            passes.push(ObjectPass {
                object: o.entity,
                trace_bind_group,
                composite_bind_group,
                workgroups: UVec2::new(extent.x.div_ceil(8), extent.y.div_ceil(8)),
            });
        }
        commands.entity(view_entity).insert(NlstViewPasses { passes, trace_pipeline, composite_pipeline });
    }
}

fn output_buffer(device: &RenderDevice, bytes: u64) -> Buffer {
    device.create_buffer(&BufferDescriptor {
        label: Some("nlst_pixels"),
        size: bytes.max(16),
        usage: BufferUsages::STORAGE,
        mapped_at_creation: false,
    })
}

//! The `Core3d` systems. After Bevy's prepass: the objects' screen
//! rectangles (one dispatch for the view), each object's trace over its
//! rectangle or its rasterised hull's pixel lists (indirect dispatches; the
//! nearest hit wins), and where the view has prepasses, the hits into them.
//! Between the opaque and transparent passes: one composite of the view's SDF
//! pixels into its main colour and depth. After Bevy's shadow passes: the same
//! traces from each shadow view, then their depth into its shadow map.

use bevy::core_pipeline::prepass::{DeferredPrepass, ViewPrepassTextures};
use bevy::pbr::{MeshViewBindGroup, ShadowView, ViewLightEntities};
use bevy::prelude::*;
use bevy::render::diagnostic::RecordDiagnostics;
use bevy::render::render_resource::*;
use bevy::render::renderer::{RenderContext, ViewQuery};
use bevy::render::view::{ViewDepthTexture, ViewTarget};
use nlst::gpu::TRACE_PARAMS_BYTES;

use super::hull_raster;
use super::pipelines::NlstPipelines;
use super::prepare::{NlstShadowPasses, NlstViewPasses, ViewTraces};

/// A camera view's traces, after Bevy's prepass.
pub(crate) fn nlst_trace_pass(
    view: ViewQuery<&NlstViewPasses>,
    pipeline_cache: Res<PipelineCache>,
    pipelines: Res<NlstPipelines>,
    time: Res<super::timing::RenderCpuTime>,
    object_stats: Res<super::object_stats::PendingObjectStats>,
    mut ctx: RenderContext,
) {
    let _timed = time.scope();
    let passes = view.into_inner();
    // GPU time of all SDF objects of the view, as `render/nlst/elapsed_gpu` in
    // the `DiagnosticsStore` when `RenderDiagnosticsPlugin` is added (timestamp queries).
    let diagnostics = ctx.diagnostic_recorder();
    let diagnostics = diagnostics.as_deref();
    let span = diagnostics.time_span(ctx.command_encoder(), "nlst");
    let timestamps = passes.traces.object_stats.as_ref().and_then(|s| s.times.as_ref()).map(|t| &t.0);
    if encode_traces(ctx.command_encoder(), &pipeline_cache, &pipelines, &passes.traces, timestamps) {
        encode_deformation_motion(ctx.command_encoder(), &pipeline_cache, &pipelines, &passes.traces);
        if let Some(stats) = &passes.traces.object_stats
            && encode_object_stats(ctx.command_encoder(), &pipeline_cache, &pipelines, &passes.traces, stats)
        {
            object_stats.push(stats.staging.clone(), stats.entities.clone(), stats.period_ns);
        }
    }
    span.end(ctx.command_encoder());
}

/// Per entry, what its pixels cost (`object_stats.wgsl`, over its
/// rectangle), counted after the traces and copied where the CPU reads it.
fn encode_object_stats(
    encoder: &mut CommandEncoder,
    pipeline_cache: &PipelineCache,
    pipelines: &NlstPipelines,
    traces: &ViewTraces,
    stats: &super::object_stats::ViewObjectStats,
) -> bool {
    let Some(pipeline) = pipelines.object_stats_id().and_then(|id| pipeline_cache.get_compute_pipeline(id)) else {
        return false;
    };
    encoder.clear_buffer(&stats.counts, 0, None);
    {
        let mut pass = encoder
            .begin_compute_pass(&ComputePassDescriptor { label: Some("nlst_object_stats"), timestamp_writes: None });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, &stats.bind_group, &[]);
        for k in 0..traces.objects.len() {
            pass.set_bind_group(1, &traces.trace_bind_group, &[k as u32 * TRACE_PARAMS_BYTES as u32]);
            pass.dispatch_workgroups_indirect(&traces.args, 12 * k as u64);
        }
    }
    encoder.copy_buffer_to_buffer(&stats.counts, 0, &stats.staging, 0, stats.counts.size());
    if let Some((query_set, resolved)) = &stats.times {
        encoder.resolve_query_set(query_set, 0..2 * traces.objects.len() as u32, resolved, 0);
        encoder.copy_buffer_to_buffer(resolved, 0, &stats.staging, stats.counts.size(), resolved.size());
    }
    true
}

/// Where the view's prepass writes a deformation's motion: per deformed
/// entry, where each of its hits was a frame ago (`deformation_motion.wgsl`,
/// over the entry's rectangle), once the traces have written the hits.
fn encode_deformation_motion(
    encoder: &mut CommandEncoder,
    pipeline_cache: &PipelineCache,
    pipelines: &NlstPipelines,
    traces: &ViewTraces,
) {
    let Some(pipeline) = pipelines.deformation_motion_id().and_then(|id| pipeline_cache.get_compute_pipeline(id))
    else {
        return;
    };
    if traces.deformation_motion.is_empty() {
        return;
    }
    let mut pass = encoder
        .begin_compute_pass(&ComputePassDescriptor { label: Some("nlst_deformation_motion"), timestamp_writes: None });
    pass.set_pipeline(pipeline);
    for (k, object) in &traces.deformation_motion {
        pass.set_bind_group(0, object, &[0]);
        pass.set_bind_group(1, &traces.trace_bind_group, &[*k as u32 * TRACE_PARAMS_BYTES as u32]);
        pass.dispatch_workgroups_indirect(&traces.args, 12 * *k as u64);
    }
}

/// Where the view has Bevy's depth, normal or motion vector prepass: the
/// traced hits into those textures, then, as Bevy's prepass does, the depth
/// copied where the main pass samples it.
pub(crate) fn nlst_prepass(
    view: ViewQuery<(
        &ViewDepthTexture,
        &ViewPrepassTextures,
        &MeshViewBindGroup,
        &NlstViewPasses,
        Has<DeferredPrepass>,
    )>,
    pipeline_cache: Res<PipelineCache>,
    time: Res<super::timing::RenderCpuTime>,
    mut ctx: RenderContext,
) {
    let _timed = time.scope();
    let (depth, textures, mesh_view, passes, deferred) = view.into_inner();
    let Some((id, motion)) = &passes.prepass else { return };
    let Some(pipeline) = pipeline_cache.get_render_pipeline(*id) else { return };
    // Bevy's prepass attachments: normals, then motion vectors.
    let mut color = vec![
        textures.normal.as_ref().map(|t| t.get_attachment()),
        textures.motion_vectors.as_ref().map(|t| t.get_attachment()),
    ];
    while color.last().is_some_and(Option::is_none) {
        color.pop();
    }
    let mut pass = ctx.command_encoder().begin_render_pass(&RenderPassDescriptor {
        label: Some("nlst_prepass"),
        color_attachments: &color,
        depth_stencil_attachment: Some(depth.get_attachment(StoreOp::Store)),
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    });
    pass.set_pipeline(pipeline);
    // No view bindings: they hold the textures this pass writes.
    pass.set_bind_group(0, &mesh_view.empty, &[]);
    pass.set_bind_group(1, &mesh_view.empty, &[]);
    pass.set_bind_group(2, &passes.composite_bind_group, &[]);
    pass.set_bind_group(3, motion, &[]);
    pass.draw(0..3, 0..1);
    drop(pass);
    if !deferred && let Some(prepass_depth) = &textures.depth {
        ctx.command_encoder().copy_texture_to_texture(
            depth.texture.as_image_copy(),
            prepass_depth.texture.texture.as_image_copy(),
            textures.size,
        );
    }
}

/// A camera view's SDF pixels into its colour and depth, after the opaque meshes.
pub(crate) fn nlst_pass(
    view: ViewQuery<(&ViewTarget, &ViewDepthTexture, &MeshViewBindGroup, &NlstViewPasses)>,
    pipeline_cache: Res<PipelineCache>,
    time: Res<super::timing::RenderCpuTime>,
    mut ctx: RenderContext,
) {
    let _timed = time.scope();
    let (target, depth, mesh_view, passes) = view.into_inner();
    // Pipelines compile asynchronously: skip frames until it exists.
    let Some(composite) = pipeline_cache.get_render_pipeline(passes.composite_pipeline) else {
        return;
    };
    let color = [Some(target.get_color_attachment())];
    let mut pass = ctx.command_encoder().begin_render_pass(&RenderPassDescriptor {
        label: Some("nlst_composite"),
        color_attachments: &color,
        depth_stencil_attachment: Some(depth.get_attachment(StoreOp::Store)),
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    });
    pass.set_pipeline(composite);
    // Bevy's view bindings (lights, shadow maps, the view), then ours.
    pass.set_bind_group(0, &mesh_view.main, &mesh_view.main_offsets);
    pass.set_bind_group(1, &mesh_view.binding_array, &[]);
    pass.set_bind_group(2, &passes.composite_bind_group, &[]);
    pass.draw(0..3, 0..1);
}

/// A camera's directional light cascades: each one's trace and depth.
pub(crate) fn nlst_directional_shadow_pass(
    view: ViewQuery<&ViewLightEntities>,
    shadow_views: Query<(&ShadowView, &NlstShadowPasses)>,
    pipeline_cache: Res<PipelineCache>,
    pipelines: Res<NlstPipelines>,
    time: Res<super::timing::RenderCpuTime>,
    mut ctx: RenderContext,
) {
    let _timed = time.scope();
    for light_view in view.into_inner().lights.iter().copied() {
        if let Ok((shadow_view, passes)) = shadow_views.get(light_view) {
            encode_shadow(&mut ctx, &pipeline_cache, &pipelines, shadow_view, passes);
        }
    }
}

/// A point light's cube face or a spot light (views of their own, shared by
/// every camera): the trace and its depth.
pub(crate) fn nlst_shared_shadow_pass(
    view: ViewQuery<(&ShadowView, &NlstShadowPasses)>,
    pipeline_cache: Res<PipelineCache>,
    pipelines: Res<NlstPipelines>,
    time: Res<super::timing::RenderCpuTime>,
    mut ctx: RenderContext,
) {
    let _timed = time.scope();
    let (shadow_view, passes) = view.into_inner();
    encode_shadow(&mut ctx, &pipeline_cache, &pipelines, shadow_view, passes);
}

/// One shadow view's traces, then their hits' depth into its shadow map,
/// kept where nearer than the meshes' (the per-pixel outputs are every
/// shadow view's: each view's trace and depth go together).
fn encode_shadow(
    ctx: &mut RenderContext,
    pipeline_cache: &PipelineCache,
    pipelines: &NlstPipelines,
    shadow_view: &ShadowView,
    passes: &NlstShadowPasses,
) {
    let Some(depth) = pipeline_cache.get_render_pipeline(pipelines.shadow_depth) else { return };
    if !encode_traces(ctx.command_encoder(), pipeline_cache, pipelines, &passes.traces, None) {
        return;
    }
    let mut pass = ctx.command_encoder().begin_render_pass(&RenderPassDescriptor {
        label: Some("nlst_shadow_depth"),
        color_attachments: &[],
        depth_stencil_attachment: Some(shadow_view.depth_attachment.get_attachment(StoreOp::Store)),
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    });
    pass.set_pipeline(depth);
    pass.set_bind_group(0, &passes.depth_bind_group, &[]);
    pass.draw(0..3, 0..1);
}

/// A view's traces: the rectangles, then per object its trace; before it, for
/// a deformed object whose start points are rasterised, the raster of its
/// hull, which ends the compute pass that the traces before it share. With
/// `timestamps` (the per-object figures), each object's trace has a pass of
/// its own, timed at its start and end (queries `2k`, `2k + 1`). False
/// (nothing encoded) until the rectangles' pipeline has compiled.
fn encode_traces(
    encoder: &mut CommandEncoder,
    pipeline_cache: &PipelineCache,
    pipelines: &NlstPipelines,
    traces: &ViewTraces,
    timestamps: Option<&wgpu::QuerySet>,
) -> bool {
    let timed = |k: usize| {
        timestamps.map(|query_set| wgpu::ComputePassTimestampWrites {
            query_set,
            beginning_of_pass_write_index: Some(2 * k as u32),
            end_of_pass_write_index: Some(2 * k as u32 + 1),
        })
    };
    let Some(rects) = pipeline_cache.get_compute_pipeline(pipelines.rects) else {
        return false;
    };
    {
        let mut pass =
            encoder.begin_compute_pass(&ComputePassDescriptor { label: Some("nlst_rects"), timestamp_writes: None });
        pass.set_pipeline(rects);
        pass.set_bind_group(0, &traces.rects_bind_group, &[]);
        pass.dispatch_workgroups((traces.objects.len() as u32).div_ceil(64), 1, 1);
    }
    let raster = pipelines.raster.ready(pipeline_cache);
    let mut k = 0;
    while k < traces.objects.len() {
        if let Some(draw) = &traces.objects[k].3 {
            // Prepared for a raster that has compiled: it stays compiled.
            let Some(raster) = raster else {
                // Not traced this frame: its queries still written (zero time).
                if timestamps.is_some() {
                    encoder.begin_compute_pass(&ComputePassDescriptor {
                        label: Some("nlst_trace_skipped"),
                        timestamp_writes: timed(k),
                    });
                }
                k += 1;
                continue;
            };
            hull_raster::encode(
                encoder,
                raster,
                &traces.raster_targets,
                &traces.raster,
                draw,
                &traces.trace_bind_group,
                &traces.args,
                k,
            );
        }
        let mut pass = encoder
            .begin_compute_pass(&ComputePassDescriptor { label: Some("nlst_trace"), timestamp_writes: timed(k) });
        // Every tracer has the same layout: the starts stay bound across
        // them (the raster's list pass, between, binds its own and rebinds).
        pass.set_bind_group(2, &traces.starts_bind_group, &[]);
        let mut current = None;
        // The object bound at group 0, and its offset: objects that share
        // their buffers (one shape without layers) follow one another in the
        // entry list, and shapes without layers share the program arena.
        let mut bound = None;
        loop {
            let (object, offset, tracer, draw) = &traces.objects[k];
            let main = pipeline_cache.get_compute_pipeline(tracer.main);
            let decided = tracer.decided.and_then(|id| pipeline_cache.get_compute_pipeline(id));
            match (main, draw, raster, decided) {
                (Some(main), Some(_), Some(raster), Some(decided)) => {
                    // Over the pixels its raster covers (raster_list.wgsl):
                    // those whose ray it decides without the walk, then the
                    // others, with those the first tracer deferred.
                    pass.set_pipeline(decided);
                    bind_tracer(&mut pass, traces, object, k);
                    pass.dispatch_workgroups_indirect(&traces.raster_targets.list_args, 0);
                    hull_raster::write_dispatch(&mut pass, raster, &traces.raster, &traces.trace_bind_group, k);
                    pass.set_pipeline(main);
                    bind_tracer(&mut pass, traces, object, k);
                    pass.set_bind_group(2, &traces.starts_bind_group, &[]);
                    pass.dispatch_workgroups_indirect(&traces.raster_targets.list_args, hull_raster::WALK_ARGS);
                    current = Some(tracer.main);
                    bound = Some((object.id(), 0));
                }
                (Some(main), None, ..) => {
                    if current != Some(tracer.main) {
                        pass.set_pipeline(main);
                        current = Some(tracer.main);
                    }
                    if bound != Some((object.id(), *offset)) {
                        pass.set_bind_group(0, object, &[*offset]);
                        bound = Some((object.id(), *offset));
                    }
                    pass.set_bind_group(1, &traces.trace_bind_group, &[k as u32 * TRACE_PARAMS_BYTES as u32]);
                    pass.dispatch_workgroups_indirect(&traces.args, 12 * k as u64);
                }
                // Its tracer still compiling: not drawn this frame.
                _ => {}
            }
            k += 1;
            if k == traces.objects.len() || traces.objects[k].3.is_some() || timestamps.is_some() {
                break;
            }
        }
    }
    true
}

/// A rasterised tracer's bind groups for view entry `k`: its object (its own
/// layout, at offset 0), the view's outputs (parameters at `k·512`); the
/// rasterised starts are bound once per pass.
fn bind_tracer(pass: &mut ComputePass, traces: &ViewTraces, object: &BindGroup, k: usize) {
    pass.set_bind_group(0, object, &[0]);
    pass.set_bind_group(1, &traces.trace_bind_group, &[k as u32 * TRACE_PARAMS_BYTES as u32]);
}

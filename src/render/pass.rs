//! The `Core3d` system: per object, trace (compute) then composite (render)
//! into the view's main colour and depth, between the opaque and transparent passes.

use bevy::prelude::*;
use bevy::render::diagnostic::RecordDiagnostics;
use bevy::render::render_resource::*;
use bevy::render::renderer::{RenderContext, ViewQuery};
use bevy::render::view::{ViewDepthTexture, ViewTarget};

use super::prepare::{GpuObjectCache, NlstViewPasses};

pub(crate) fn nlst_pass(
    view: ViewQuery<(&ViewTarget, &ViewDepthTexture, &NlstViewPasses)>,
    pipeline_cache: Res<PipelineCache>,
    objects: Res<GpuObjectCache>,
    mut ctx: RenderContext,
) {
    let (target, depth, passes) = view.into_inner();
    // Pipelines compile asynchronously: skip frames until both exist.
    let (Some(trace), Some(composite)) = (
        pipeline_cache.get_compute_pipeline(passes.trace_pipeline),
        pipeline_cache.get_render_pipeline(passes.composite_pipeline),
    ) else {
        return;
    };
    // GPU time of all SDF objects of the view, as `render/nlst/elapsed_gpu` in
    // the `DiagnosticsStore` when `RenderDiagnosticsPlugin` is added (timestamp queries).
    let diagnostics = ctx.diagnostic_recorder();
    let diagnostics = diagnostics.as_deref();
    let span = diagnostics.time_span(ctx.command_encoder(), "nlst");
    for p in &passes.passes {
        let Some(object) = objects.0.get(&p.object) else { continue };
        {
            let mut pass = ctx
                .command_encoder()
                .begin_compute_pass(&ComputePassDescriptor { label: Some("nlst_trace"), timestamp_writes: None });
            pass.set_pipeline(trace);
            pass.set_bind_group(0, &object.bind_group, &[]);
            pass.set_bind_group(1, &p.trace_bind_group, &[]);
            pass.dispatch_workgroups(p.workgroups.x, p.workgroups.y, 1);
        }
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
        pass.set_bind_group(0, &p.composite_bind_group, &[]);
        pass.draw(0..3, 0..1);
    }
    span.end(ctx.command_encoder());
}

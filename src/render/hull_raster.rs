//! NLST's start points from the deformed hull rasterised from the camera
//! (`hull_raster.wgsl`, docs/design.md "Start points"): per deformed object
//! in a camera's view, two depth-tested passes of its triangles write, per
//! pixel, the triangle of the nearest entry (the first pass also keeping the
//! depths of the nearest entry and of the next one behind it), and of the
//! nearest exit, flagged where that next entry comes before it; the tracer (`raster_starts.wgsl`, its bind group 2)
//! takes its first segment from them instead of walking the BVH. Then
//! (`raster_list.wgsl`) the pixels they cover are listed in two lists: those
//! whose whole ray the raster decides go to the tracer without the walk
//! (`trace_decided`), the others to the one with it (`trace_main`), each
//! dispatched over its list, not the object's rectangle. The images and
//! lists are the view's, kept from object to object: each pass clears them
//! over its object's screen rectangle alone (a quad drawn first), and the
//! list pass zeroes the entries' depths it read, so what a frame's raster
//! costs follows what its objects cover, not the view's size.

use super::kept_bind_group::Bound;
use bevy::prelude::*;
use bevy::render::render_resource::binding_types::{
    storage_buffer_read_only_sized, storage_buffer_sized, texture_2d, uniform_buffer_sized,
};
use bevy::render::render_resource::*;
use bevy::render::renderer::RenderDevice;
use nlst::gpu::TRACE_PARAMS_BYTES;
use std::num::NonZeroU64;

const TRIANGLE_FORMAT: TextureFormat = TextureFormat::R32Uint;
const DEPTH_FORMAT: TextureFormat = TextureFormat::Depth32Float;

/// The layouts and the raster's and lists' pipelines.
pub(crate) struct HullRasterPipelines {
    /// Per object: its triangles (words), layout and deformed vertices.
    pub object_layout: BindGroupLayoutDescriptor,
    /// Per view: the objects' trace parameters (dynamic offset) and screen
    /// rectangles (what each pass clears).
    pub params_layout: BindGroupLayoutDescriptor,
    /// Per view: the depths of the nearest entry and of the next behind it
    /// per pixel, written by the first pass, read by the second.
    pub depths_layout: BindGroupLayoutDescriptor,
    /// Per view: two triangle images and the covered-pixel lists, the
    /// tracer's bind group 2.
    pub starts_layout: BindGroupLayoutDescriptor,
    /// Per view: the images, the lists and the tracers' dispatches over them
    /// (the list passes' group 0; their group 1 is the tracer's).
    pub list_layout: BindGroupLayoutDescriptor,
    clear: CachedRenderPipelineId,
    entries: CachedRenderPipelineId,
    next: CachedRenderPipelineId,
    list_covered: CachedComputePipelineId,
    list_dispatch: CachedComputePipelineId,
}

impl HullRasterPipelines {
    /// `list_shader` is `raster_list.wgsl`; `trace_layout` the tracer's group 1.
    pub fn queue(
        shader: &Handle<Shader>,
        list_shader: &Handle<Shader>,
        trace_layout: &BindGroupLayoutDescriptor,
        pipeline_cache: &PipelineCache,
    ) -> Self {
        let vertex = ShaderStages::VERTEX;
        let object_layout = BindGroupLayoutDescriptor::new(
            "nlst_raster_object_layout",
            &BindGroupLayoutEntries::sequential(
                vertex,
                (
                    storage_buffer_read_only_sized(false, None),
                    uniform_buffer_sized(false, None),
                    storage_buffer_read_only_sized(false, None),
                ),
            ),
        );
        let params_layout = BindGroupLayoutDescriptor::new(
            "nlst_raster_params_layout",
            &BindGroupLayoutEntries::sequential(
                vertex | ShaderStages::FRAGMENT,
                (
                    uniform_buffer_sized(true, NonZeroU64::new(TRACE_PARAMS_BYTES)),
                    storage_buffer_read_only_sized(false, None),
                ),
            ),
        );
        let depths_layout = BindGroupLayoutDescriptor::new(
            "nlst_raster_depths_layout",
            &BindGroupLayoutEntries::single(ShaderStages::FRAGMENT, storage_buffer_sized(false, None)),
        );
        let uint = || texture_2d(TextureSampleType::Uint);
        let starts_layout = BindGroupLayoutDescriptor::new(
            "nlst_raster_starts_layout",
            &BindGroupLayoutEntries::sequential(
                ShaderStages::COMPUTE,
                (uint(), uint(), storage_buffer_sized(false, None)),
            ),
        );
        let list_layout = BindGroupLayoutDescriptor::new(
            "nlst_raster_list_layout",
            &BindGroupLayoutEntries::sequential(
                ShaderStages::COMPUTE,
                (
                    uint(),
                    uint(),
                    storage_buffer_sized(false, None),
                    storage_buffer_sized(false, None),
                    storage_buffer_sized(false, None),
                ),
            ),
        );
        let list_pipeline = |label: &'static str, entry: &'static str| {
            pipeline_cache.queue_compute_pipeline(ComputePipelineDescriptor {
                label: Some(label.into()),
                layout: vec![list_layout.clone(), trace_layout.clone()],
                shader: list_shader.clone(),
                entry_point: Some(entry.into()),
                ..default()
            })
        };
        // `next`: the second pass's shader (the nearest exit), else the
        // entries'; `compare`: the depth test (the quad that clears the
        // object's rectangle first writes over whatever is there).
        let pipeline =
            |label: &'static str, next: bool, vertex_entry: &'static str, fragment: &'static str, compare| {
                let layout = vec![object_layout.clone(), params_layout.clone(), depths_layout.clone()];
                let shader_defs: Vec<bevy::shader::ShaderDefVal> =
                    if next { vec!["NLST_RASTER_NEXT".into()] } else { vec![] };
                pipeline_cache.queue_render_pipeline(RenderPipelineDescriptor {
                    label: Some(label.into()),
                    layout,
                    vertex: VertexState {
                        shader: shader.clone(),
                        entry_point: Some(vertex_entry.into()),
                        shader_defs: shader_defs.clone(),
                        ..default()
                    },
                    fragment: Some(FragmentState {
                        shader: shader.clone(),
                        entry_point: Some(fragment.into()),
                        shader_defs,
                        targets: vec![Some(ColorTargetState {
                            format: TRIANGLE_FORMAT,
                            blend: None,
                            write_mask: ColorWrites::ALL,
                        })],
                    }),
                    // Reverse Z: the nearest crossing has the greatest depth.
                    depth_stencil: Some(DepthStencilState {
                        format: DEPTH_FORMAT,
                        depth_write_enabled: Some(true),
                        depth_compare: Some(compare),
                        stencil: default(),
                        bias: default(),
                    }),
                    ..default()
                })
            };
        HullRasterPipelines {
            clear: pipeline("nlst_raster_clear", false, "clear_rect_vertex", "clear_rect", CompareFunction::Always),
            entries: pipeline(
                "nlst_raster_entries",
                false,
                "raster_vertex",
                "raster_triangle",
                CompareFunction::Greater,
            ),
            next: pipeline("nlst_raster_next", true, "raster_vertex", "raster_nearest_exit", CompareFunction::Greater),
            list_covered: list_pipeline("nlst_raster_list_covered", "list_covered_pixels"),
            list_dispatch: list_pipeline("nlst_raster_list_dispatch", "list_dispatch"),
            list_layout,
            object_layout,
            params_layout,
            depths_layout,
            starts_layout,
        }
    }

    /// The two passes' pipelines and the lists' two, once compiled.
    pub fn ready<'a>(&self, pipeline_cache: &'a PipelineCache) -> Option<RasterPipelines<'a>> {
        Some(RasterPipelines {
            clear: pipeline_cache.get_render_pipeline(self.clear)?,
            passes: [pipeline_cache.get_render_pipeline(self.entries)?, pipeline_cache.get_render_pipeline(self.next)?],
            list: [
                pipeline_cache.get_compute_pipeline(self.list_covered)?,
                pipeline_cache.get_compute_pipeline(self.list_dispatch)?,
            ],
        })
    }
}

/// The compiled pipelines: the two passes, then listing the covered pixels
/// and writing the tracers' dispatches over them.
#[derive(Clone, Copy)]
pub(crate) struct RasterPipelines<'a> {
    clear: &'a RenderPipeline,
    passes: [&'a RenderPipeline; 2],
    list: [&'a ComputePipeline; 2],
}

/// A view's images: a triangle per pixel for each pass, their depth
/// buffers, and the entries pass's two depths per pixel.
#[derive(Clone)]
pub(crate) struct RasterTargets {
    entry: TextureView,
    next: TextureView,
    entry_depths: Buffer,
    entry_depth: TextureView,
    depth: TextureView,
    /// The covered pixels: the two lists (`pixel_lists.wgsl`).
    list: Buffer,
    /// The tracers' indirect dispatches: over the decided list (offset 0),
    /// then over the walk list (offset [`WALK_ARGS`]).
    pub list_args: Buffer,
    /// Their size in pixels.
    pub size: UVec2,
}

impl RasterTargets {
    /// Images of `size` pixels (a view that rasterises nothing holds 1×1 ones,
    /// which its tracers bind but never read).
    pub fn new(device: &RenderDevice, size: UVec2) -> Self {
        let size = size.max(UVec2::ONE);
        let image = |label: &'static str, format: TextureFormat| {
            device
                .create_texture(&TextureDescriptor {
                    label: Some(label),
                    size: Extent3d { width: size.x, height: size.y, depth_or_array_layers: 1 },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: TextureDimension::D2,
                    format,
                    usage: TextureUsages::RENDER_ATTACHMENT | TextureUsages::TEXTURE_BINDING,
                    view_formats: &[],
                })
                .create_view(&TextureViewDescriptor::default())
        };
        RasterTargets {
            entry: image("nlst_raster_entry", TRIANGLE_FORMAT),
            next: image("nlst_raster_next", TRIANGLE_FORMAT),
            entry_depths: device.create_buffer(&BufferDescriptor {
                label: Some("nlst_raster_entry_depths"),
                size: 8 * size.x as u64 * size.y as u64,
                usage: BufferUsages::STORAGE,
                mapped_at_creation: false,
            }),
            entry_depth: image("nlst_raster_entry_depth", DEPTH_FORMAT),
            depth: image("nlst_raster_depth", DEPTH_FORMAT),
            list: device.create_buffer(&BufferDescriptor {
                label: Some("nlst_raster_list"),
                size: 4 * nlst::gpu::pixel_list_words(size.x, size.y),
                usage: BufferUsages::STORAGE | BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            list_args: device.create_buffer(&BufferDescriptor {
                label: Some("nlst_raster_list_args"),
                size: 24,
                usage: BufferUsages::STORAGE | BufferUsages::INDIRECT,
                mapped_at_creation: false,
            }),
            size,
        }
    }

    /// Bytes of its images and lists.
    pub fn bytes(&self) -> u64 {
        // Four images of 4 bytes a pixel, the entries' 8, the lists, the dispatches.
        24 * self.size.x as u64 * self.size.y as u64 + 4 * nlst::gpu::pixel_list_words(self.size.x, self.size.y) + 24
    }

    /// What the tracer's bind group 2 binds.
    pub fn starts_bound(&self) -> [Bound<'_>; 3] {
        [Bound::View(&self.entry), Bound::View(&self.next), Bound::Buffer(&self.list)]
    }

    /// What the list passes' group 0 binds.
    pub fn list_bound(&self) -> [Bound<'_>; 5] {
        [
            Bound::View(&self.entry),
            Bound::View(&self.next),
            Bound::Buffer(&self.entry_depths),
            Bound::Buffer(&self.list),
            Bound::Buffer(&self.list_args),
        ]
    }

    /// What the passes' bind group 2 binds.
    pub fn depths_bound(&self) -> [Bound<'_>; 1] {
        [Bound::Buffer(&self.entry_depths)]
    }
}

/// What one object's raster needs: its bind group and triangle count.
#[derive(Clone)]
pub(crate) struct RasterDraw {
    pub object: BindGroup,
    pub triangles: u32,
}

/// A view's bind groups for the passes.
pub(crate) struct RasterView {
    pub params: BindGroup,
    /// The passes' group 2: the entries' depths per pixel.
    pub depths: BindGroup,
    /// The list passes' group 0.
    pub list: BindGroup,
}

/// Where the walk list's dispatch is in [`RasterTargets::list_args`].
pub(crate) const WALK_ARGS: u64 = 12;

/// The two passes for view entry `k` (parameters at `k·512`), then the
/// lists of the pixels they cover in its rectangle (dispatched over
/// `rect_args` at `12·k`, the tracer's group 1 `trace_view`) and the
/// tracers' dispatches over them (`targets.list_args`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn encode(
    encoder: &mut CommandEncoder,
    pipelines: RasterPipelines,
    targets: &RasterTargets,
    view: &RasterView,
    draw: &RasterDraw,
    trace_view: &BindGroup,
    rect_args: &Buffer,
    k: usize,
) {
    let offset = [k as u32 * TRACE_PARAMS_BYTES as u32];
    // Each pass clears its images over the object's rectangle alone (the
    // entries' depths are zero there: the last list pass zeroed them), not
    // the whole view: the clears cost what the object covers.
    let passes = [(&targets.entry, &targets.entry_depth), (&targets.next, &targets.depth)];
    for (pass_index, (color, depth)) in passes.into_iter().enumerate() {
        let mut pass = encoder.begin_render_pass(&RenderPassDescriptor {
            label: Some("nlst_hull_raster"),
            color_attachments: &[Some(RenderPassColorAttachment {
                view: color,
                depth_slice: None,
                resolve_target: None,
                ops: Operations { load: LoadOp::Load, store: StoreOp::Store },
            })],
            depth_stencil_attachment: Some(RenderPassDepthStencilAttachment {
                view: depth,
                depth_ops: Some(Operations { load: LoadOp::Load, store: StoreOp::Store }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_bind_group(0, &draw.object, &[]);
        pass.set_bind_group(1, &view.params, &offset);
        pass.set_bind_group(2, &view.depths, &[]);
        pass.set_pipeline(pipelines.clear);
        pass.draw(0..6, 0..1);
        pass.set_pipeline(pipelines.passes[pass_index]);
        pass.draw(0..3 * draw.triangles, 0..1);
    }
    // The lists' counts and their blocks' words.
    encoder.clear_buffer(&targets.list, 0, Some(8));
    encoder.clear_buffer(&targets.list, 4 * nlst::gpu::pixel_list_blocks_start(targets.size.x, targets.size.y), None);
    let mut pass =
        encoder.begin_compute_pass(&ComputePassDescriptor { label: Some("nlst_raster_list"), timestamp_writes: None });
    pass.set_bind_group(0, &view.list, &[]);
    pass.set_bind_group(1, trace_view, &offset);
    pass.set_pipeline(pipelines.list[0]);
    pass.dispatch_workgroups_indirect(rect_args, 12 * k as u64);
    write_dispatch(&mut pass, pipelines, view, trace_view, k);
}

/// Writes the tracers' dispatches over the lists as they now are: after the
/// lists are made, and again after the decided tracer (which defers pixels
/// to the walk list). Leaves the list passes' bind groups set.
pub(crate) fn write_dispatch(
    pass: &mut ComputePass,
    pipelines: RasterPipelines,
    view: &RasterView,
    trace_view: &BindGroup,
    k: usize,
) {
    pass.set_bind_group(0, &view.list, &[]);
    pass.set_bind_group(1, trace_view, &[k as u32 * TRACE_PARAMS_BYTES as u32]);
    pass.set_pipeline(pipelines.list[1]);
    pass.dispatch_workgroups(1, 1, 1);
}

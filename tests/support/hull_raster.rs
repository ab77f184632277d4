//! The deformed hull rasterised for NLST's start points (`hull_raster.wgsl`),
//! in plain wgpu as the plugin's render pass runs it: the two passes, the
//! per-pixel triangle images the tracer reads (its bind group 2) and the
//! lists of covered pixels the tracers are dispatched over.

/// The pipelines of the two passes and the list, and their layouts.
pub struct HullRaster {
    object_layout: wgpu::BindGroupLayout,
    params_layout: wgpu::BindGroupLayout,
    depths_layout: wgpu::BindGroupLayout,
    /// The quad that clears the object's rectangle at the start of each pass.
    clear: wgpu::RenderPipeline,
    /// The tracer's bind group 2: two triangle images and the pixel lists.
    pub starts_layout: wgpu::BindGroupLayout,
    entries: wgpu::RenderPipeline,
    next: wgpu::RenderPipeline,
    /// The covered-pixel list (`raster_list.wgsl`) and its layouts.
    list_layout: wgpu::BindGroupLayout,
    list_covered: wgpu::ComputePipeline,
    list_dispatch: wgpu::ComputePipeline,
}

/// A view's images: the triangle per pixel of each pass, their depth
/// buffers, and the entries pass's two depths per pixel.
pub struct RasterTargets {
    entry: wgpu::TextureView,
    next: wgpu::TextureView,
    /// The passes' group 2: the entries' depths per pixel (zero but where a
    /// pass is under way: each list pass zeroes its rectangle's).
    depths: wgpu::BindGroup,
    entry_depth: wgpu::TextureView,
    depth: wgpu::TextureView,
    pub(crate) size: [u32; 2],
    /// The covered pixels: the two lists' counts, each list's slots, then
    /// the blocks' words (pixel_lists.wgsl).
    pub list: wgpu::Buffer,
    /// The tracers' indirect dispatches: over the decided list (offset 0),
    /// then over the walk list (offset [`WALK_ARGS`]).
    pub list_args: wgpu::Buffer,
    /// The list passes' group 0.
    list_group: wgpu::BindGroup,
    /// The tracer's bind group 2.
    pub starts: wgpu::BindGroup,
}

/// Where the walk list's dispatch is in `list_args`.
pub const WALK_ARGS: u64 = 12;

const TRIANGLE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

fn entry(binding: u32, visibility: wgpu::ShaderStages, ty: wgpu::BindingType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry { binding, visibility, ty, count: None }
}

fn texture(sample_type: wgpu::TextureSampleType) -> wgpu::BindingType {
    wgpu::BindingType::Texture { sample_type, view_dimension: wgpu::TextureViewDimension::D2, multisampled: false }
}

impl HullRaster {
    /// `trace_view_layout`: the tracer's group 1, which the list pass shares.
    pub fn new(device: &wgpu::Device, trace_view_layout: &wgpu::BindGroupLayout) -> HullRaster {
        use super::device::{storage, uniform};
        let vertex = wgpu::ShaderStages::VERTEX;
        let layout = |entries: &[wgpu::BindGroupLayoutEntry]| {
            device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: None, entries })
        };
        let object_layout =
            layout(&[entry(0, vertex, storage(true)), entry(1, vertex, uniform()), entry(2, vertex, storage(true))]);
        let fragment = wgpu::ShaderStages::FRAGMENT;
        let params_layout = layout(&[entry(0, vertex | fragment, uniform()), entry(1, vertex, storage(true))]);
        let depths_layout = layout(&[entry(0, fragment, storage(false))]);
        let uint = texture(wgpu::TextureSampleType::Uint);
        let compute = wgpu::ShaderStages::COMPUTE;
        let starts_layout =
            layout(&[entry(0, compute, uint), entry(1, compute, uint), entry(2, compute, storage(false))]);
        let list_layout = layout(&[
            entry(0, compute, uint),
            entry(1, compute, uint),
            entry(2, compute, storage(false)),
            entry(3, compute, storage(false)),
            entry(4, compute, storage(false)),
        ]);
        let list_module = super::device::shader_module(device, "raster list", bevy_nlst::shaders::raster_list_shader());
        let list_pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: None,
            bind_group_layouts: &[Some(&list_layout), Some(trace_view_layout)],
            immediate_size: 0,
        });
        let list_pipeline = |entry: &str| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&list_pipeline_layout),
                module: &list_module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let (list_covered, list_dispatch) = (list_pipeline("list_covered_pixels"), list_pipeline("list_dispatch"));
        let modules = [false, true].map(|next| {
            super::device::shader_module(device, "hull raster", bevy_nlst::shaders::hull_raster_shader(next))
        });
        // Each pass keeps the nearest fragment (`Greater`: reverse Z); the
        // quad each starts with (`Always`) writes over whatever is there.
        let pipeline = |next: bool,
                        vertex: &str,
                        fragment: &str,
                        compare: wgpu::CompareFunction,
                        groups: &[Option<&wgpu::BindGroupLayout>]| {
            let module = &modules[next as usize];
            let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: None,
                bind_group_layouts: groups,
                immediate_size: 0,
            });
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some("hull raster"),
                layout: Some(&layout),
                vertex: wgpu::VertexState {
                    module,
                    entry_point: Some(vertex),
                    compilation_options: Default::default(),
                    buffers: &[],
                },
                primitive: wgpu::PrimitiveState::default(),
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(true),
                    depth_compare: Some(compare),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module,
                    entry_point: Some(fragment),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: TRIANGLE_FORMAT,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let groups = [Some(&object_layout), Some(&params_layout), Some(&depths_layout)];
        let (always, greater) = (wgpu::CompareFunction::Always, wgpu::CompareFunction::Greater);
        let clear = pipeline(false, "clear_rect_vertex", "clear_rect", always, &groups);
        let entries = pipeline(false, "raster_vertex", "raster_triangle", greater, &groups);
        let next = pipeline(true, "raster_vertex", "raster_nearest_exit", greater, &groups);
        HullRaster {
            clear,
            object_layout,
            params_layout,
            depths_layout,
            starts_layout,
            entries,
            next,
            list_layout,
            list_covered,
            list_dispatch,
        }
    }

    /// Images of `size` pixels.
    pub fn targets(&self, device: &wgpu::Device, size: [u32; 2]) -> RasterTargets {
        let image = |format: wgpu::TextureFormat| {
            device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some("hull raster"),
                    size: wgpu::Extent3d { width: size[0].max(1), height: size[1].max(1), depth_or_array_layers: 1 },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
                    view_formats: &[],
                })
                .create_view(&Default::default())
        };
        let (entry, next) = (image(TRIANGLE_FORMAT), image(TRIANGLE_FORMAT));
        let buffer = |size: u64, usage: wgpu::BufferUsages| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("raster list"),
                size,
                usage,
                mapped_at_creation: false,
            })
        };
        let list = buffer(
            4 * bevy_nlst::nlst::gpu::pixel_list_words(size[0].max(1), size[1].max(1)),
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
        );
        let list_args = buffer(24, wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::INDIRECT);
        let entry_depths = buffer(8 * size[0].max(1) as u64 * size[1].max(1) as u64, wgpu::BufferUsages::STORAGE);
        let entry_depth = image(DEPTH_FORMAT);
        let depths = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("raster depths"),
            layout: &self.depths_layout,
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: entry_depths.as_entire_binding() }],
        });
        let view = wgpu::BindingResource::TextureView;
        let list_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("raster list"),
            layout: &self.list_layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: view(&entry) },
                wgpu::BindGroupEntry { binding: 1, resource: view(&next) },
                wgpu::BindGroupEntry { binding: 2, resource: entry_depths.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 3, resource: list.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 4, resource: list_args.as_entire_binding() },
            ],
        });
        let starts = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("raster starts"),
            layout: &self.starts_layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: wgpu::BindingResource::TextureView(&entry) },
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::TextureView(&next) },
                wgpu::BindGroupEntry { binding: 2, resource: list.as_entire_binding() },
            ],
        });
        RasterTargets {
            entry,
            next,
            depths,
            entry_depth,
            depth: image(DEPTH_FORMAT),
            size,
            list,
            list_args,
            list_group,
            starts,
        }
    }

    /// The two passes for one object: its buffers `words`, `layout` (the
    /// uniform) and `deformed`, its `params` uniform, `triangles` of them;
    /// then the lists of the pixels they cover in its rectangle and the
    /// tracers' dispatches over them (`targets.list_args`), with the
    /// tracer's group 1 (`trace_view`: params, outputs, rectangles).
    #[allow(clippy::too_many_arguments)]
    pub fn encode(
        &self,
        device: &wgpu::Device,
        encoder: &mut wgpu::CommandEncoder,
        targets: &RasterTargets,
        words: &wgpu::Buffer,
        layout: &wgpu::Buffer,
        deformed: &wgpu::Buffer,
        params: &wgpu::Buffer,
        rects: &wgpu::Buffer,
        trace_view: &wgpu::BindGroup,
        triangles: u32,
        rect_extent: [u32; 2],
    ) {
        let group = |layout: &wgpu::BindGroupLayout, entries: &[wgpu::BindingResource]| {
            let entries: Vec<wgpu::BindGroupEntry> = entries
                .iter()
                .enumerate()
                .map(|(i, r)| wgpu::BindGroupEntry { binding: i as u32, resource: r.clone() })
                .collect();
            device.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout, entries: &entries })
        };
        let object = group(
            &self.object_layout,
            &[words.as_entire_binding(), layout.as_entire_binding(), deformed.as_entire_binding()],
        );
        let view = group(&self.params_layout, &[params.as_entire_binding(), rects.as_entire_binding()]);
        // Each pass clears its images over the rectangle alone (the entries'
        // depths are zero there: the last list pass zeroed them).
        let passes =
            [(&self.entries, &targets.entry, &targets.entry_depth), (&self.next, &targets.next, &targets.depth)];
        for (pipeline, color, depth) in passes {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("hull raster"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: color,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations { load: wgpu::LoadOp::Load, store: wgpu::StoreOp::Store },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: depth,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Load, store: wgpu::StoreOp::Store }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_bind_group(0, &object, &[]);
            pass.set_bind_group(1, &view, &[]);
            pass.set_bind_group(2, &targets.depths, &[]);
            pass.set_pipeline(&self.clear);
            pass.draw(0..6, 0..1);
            pass.set_pipeline(pipeline);
            pass.draw(0..3 * triangles, 0..1);
        }
        // The lists' counts and their blocks' words.
        encoder.clear_buffer(&targets.list, 0, Some(8));
        let blocks = 4 * bevy_nlst::nlst::gpu::pixel_list_blocks_start(targets.size[0].max(1), targets.size[1].max(1));
        encoder.clear_buffer(&targets.list, blocks, None);
        let mut pass = encoder.begin_compute_pass(&Default::default());
        pass.set_bind_group(0, &targets.list_group, &[]);
        pass.set_bind_group(1, trace_view, &[]);
        pass.set_pipeline(&self.list_covered);
        // Over the traced rectangle (the whole image, or the object's).
        pass.dispatch_workgroups(rect_extent[0].div_ceil(8), rect_extent[1].div_ceil(8), 1);
        drop(pass);
        self.write_dispatch(encoder, targets, trace_view);
    }

    /// Writes the tracers' dispatches over the lists as they now are: after
    /// the lists are made, and again after the decided tracer (which defers
    /// pixels to the walk list).
    pub fn write_dispatch(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        targets: &RasterTargets,
        trace_view: &wgpu::BindGroup,
    ) {
        let mut pass = encoder.begin_compute_pass(&Default::default());
        pass.set_bind_group(0, &targets.list_group, &[]);
        pass.set_bind_group(1, trace_view, &[]);
        pass.set_pipeline(&self.list_dispatch);
        pass.dispatch_workgroups(1, 1, 1);
    }
}

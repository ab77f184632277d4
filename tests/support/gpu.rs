//! A headless wgpu device (lavapipe in CI) running the plugin's tracing shader
//! on an encoded object: the GPU side of the GPU–CPU parity tests.

use bevy_nlst::nlst::gpu::{
    GpuObject, GpuTraceParams, INFO_DECIDED_BIT, INFO_FORCED_BIT, INFO_FRINGE_BIT, INFO_RASTER_BIT, f32_bytes,
    u32_bytes,
};
use wgpu::util::DeviceExt;

// A child module, so the examples that include this file get it too.
#[path = "device.rs"]
pub mod device;
#[path = "hull_raster.rs"]
pub mod hull_raster;
use device::{compute_entry, storage, uniform, vulkan_device_info};
use hull_raster::HullRaster;

pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub adapter: String,
    object_layout: wgpu::BindGroupLayout,
    view_layout: wgpu::BindGroupLayout,
    pipeline: wgpu::ComputePipeline,
    /// The same shader's `trace_decided`, for the pixels whose ray the
    /// raster decides (compiled on first use; `pipeline` takes the rest).
    decided: std::sync::OnceLock<wgpu::ComputePipeline>,
    trace_source: String,
    trace_layout: wgpu::PipelineLayout,
    baseline: std::sync::OnceLock<wgpu::ComputePipeline>,
    deform_vertices: [wgpu::ComputePipeline; 2],
    refit_chunks: wgpu::ComputePipeline,
    refit_nodes: wgpu::ComputePipeline,
    raster: HullRaster,
    /// NLST's first segments from the rasterised hull in perspective views
    /// (as the plugin traces them); false: from the BVH walk alone.
    pub raster_starts: bool,
    /// Trace (and list the raster's pixels) over the object's screen
    /// rectangle from its deformed bounds, as the plugin does (`rects.wgsl`,
    /// mirrored by [`screen_rect`]); false: over the whole image.
    pub in_screen_rect: bool,
    /// Rasterise every object into one set of images and lists, kept from one
    /// trace to the next, as the plugin keeps a view's for its objects and
    /// frames; false: fresh ones per trace.
    pub reuse_raster_targets: bool,
    raster_targets: std::sync::Mutex<Option<hull_raster::RasterTargets>>,
    /// How timed work is timed.
    timing: Timing,
}

/// How the benchmarks time a submission: on a GPU by timestamp queries
/// written before and after its work; on a CPU device (lavapipe), whose
/// timestamps do not bracket compute work, by the wall-clock time of the
/// submission and the wait for it. `NLST_GPU_TIMING=wall` or `timestamps`
/// chooses (timestamps only where the device has them).
enum Timing {
    Wall,
    Timestamps { queries: wgpu::QuerySet, resolved: wgpu::Buffer, read: wgpu::Buffer, period_ns: f64 },
}

impl Timing {
    fn new(device: &wgpu::Device, queue: &wgpu::Queue, info: &wgpu::AdapterInfo) -> Timing {
        let needed = wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS;
        let wanted = match std::env::var("NLST_GPU_TIMING").as_deref() {
            Ok("wall") => false,
            Ok("timestamps") => true,
            _ => info.device_type != wgpu::DeviceType::Cpu,
        };
        if !wanted || !device.features().contains(needed) {
            return Timing::Wall;
        }
        let buffer = |label, usage| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: 16,
                usage,
                mapped_at_creation: false,
            })
        };
        Timing::Timestamps {
            queries: device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("timing"),
                ty: wgpu::QueryType::Timestamp,
                count: 2,
            }),
            resolved: buffer("timing resolved", wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC),
            read: buffer("timing read", wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST),
            period_ns: queue.get_timestamp_period() as f64,
        }
    }
}

/// The trace pass's stages: the hull's raster passes and the lists they fill.
pub const STAGE_RASTER: u32 = 1;
/// The trace of the pixels the raster decides (no BVH walk).
pub const STAGE_DECIDED: u32 = 2;
/// The main trace (over the raster's other pixels, or the rectangle).
pub const STAGE_TRACE: u32 = 4;
/// The whole pass.
pub const STAGE_ALL: u32 = STAGE_RASTER | STAGE_DECIDED | STAGE_TRACE;

/// What the shader wrote for one pixel.
#[derive(Clone, Copy, Debug)]
pub struct GpuPixel {
    pub t: f32,
    pub normal: [f32; 3],
    pub outcome: u32,
    pub segment: u32,
    /// NLST stepped across a jump in J with a forced substep.
    pub forced: bool,
    /// The first segment came from the rasterised hull (or it showed none).
    pub rasterised: bool,
    /// The raster decided the whole ray: traced without the BVH walk.
    pub decided: bool,
    /// The list pass put the pixel in the decided list (its bit is set in
    /// the word of a block the list holds), read back after the trace: what
    /// `decided` shows, plus the pixels the decided tracer deferred to the
    /// walk.
    pub listed_decided: bool,
    /// A miss within a pixel of the surface: `t` and `normal[0]` hold its
    /// closest approach's world t and distance in footprints.
    pub fringe: bool,
    pub steps: u32,
    pub sdf_evals: u32,
    pub jac_evals: u32,
    /// The hit's rest point, where [`GpuTraceParams::write_rest`] asked for it.
    pub rest: Option<[f32; 3]>,
}

impl GpuPixel {
    /// SDF plus Jacobian evaluations: the work per pixel.
    pub fn evals(&self) -> u32 {
        self.sdf_evals + self.jac_evals
    }
}

impl Gpu {
    /// One device and compiled pipeline for all tests of a binary (compiling the
    /// tracer takes lavapipe most of a test's time).
    pub fn shared() -> &'static Gpu {
        static GPU: std::sync::OnceLock<Gpu> = std::sync::OnceLock::new();
        GPU.get_or_init(Gpu::new)
    }

    /// The first Vulkan adapter, or a panic that says what to install.
    pub fn new() -> Gpu {
        Self::with_trace_shader(bevy_nlst::shaders::trace_shader())
    }

    /// As [`Self::new`] with another tracing shader (experiments).
    pub fn with_trace_shader(trace_source: String) -> Gpu {
        let (device, queue, info) = vulkan_device_info("nlst parity");
        let timing = Timing::new(&device, &queue, &info);
        let name = info.name;
        let (entry, uniform) = (compute_entry, uniform());
        let layout = |entries: &[wgpu::BindGroupLayoutEntry]| {
            device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: None, entries })
        };
        let object_layout = layout(&[
            entry(0, storage(true)),
            entry(1, storage(true)),
            entry(2, uniform),
            entry(3, storage(false)),
            entry(4, uniform),
        ]);
        let view_layout = layout(&[
            entry(0, uniform),
            entry(1, storage(false)),
            entry(2, storage(false)),
            entry(3, storage(false)),
            entry(4, storage(true)),
            entry(5, storage(false)),
        ]);
        let raster = HullRaster::new(&device, &view_layout);
        let trace_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: None,
            bind_group_layouts: &[Some(&object_layout), Some(&view_layout), Some(&raster.starts_layout)],
            immediate_size: 0,
        });
        let update_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: None,
            bind_group_layouts: &[Some(&object_layout)],
            immediate_size: 0,
        });
        let pipeline = compile(&device, &trace_layout, trace_source.clone(), "trace_main", &name);
        let update = bevy_nlst::shaders::hull_update_shader();
        // Per object, the variant that reads its layer floats where they are.
        let deform_vertices = [false, true].map(|uniform| {
            let source = bevy_nlst::shaders::hull_update_shader_for(uniform);
            compile(&device, &update_layout, source, "deform_vertices", &name)
        });
        let refit_chunks = compile(&device, &update_layout, update.clone(), "refit_chunks", &name);
        let refit_nodes = compile(&device, &update_layout, update, "refit_nodes", &name);
        Gpu {
            device,
            queue,
            adapter: name,
            object_layout,
            view_layout,
            pipeline,
            decided: Default::default(),
            trace_source,
            trace_layout,
            baseline: Default::default(),
            deform_vertices,
            refit_chunks,
            refit_nodes,
            raster,
            raster_starts: true,
            in_screen_rect: false,
            reuse_raster_targets: false,
            raster_targets: std::sync::Mutex::new(None),
            timing,
        }
    }

    /// How this device's work is timed: "timestamp queries" or "wall clock".
    pub fn timing(&self) -> &'static str {
        match self.timing {
            Timing::Wall => "wall clock (submit and wait)",
            Timing::Timestamps { .. } => "timestamp queries",
        }
    }

    /// Encodes `work`, submits it alone and waits for it: its time in ms
    /// ([`Timing`]).
    fn timed(&self, work: impl FnOnce(&mut wgpu::CommandEncoder)) -> f64 {
        let mut encoder = self.device.create_command_encoder(&Default::default());
        match &self.timing {
            Timing::Wall => {
                work(&mut encoder);
                let start = std::time::Instant::now();
                self.queue.submit([encoder.finish()]);
                self.device.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
                start.elapsed().as_secs_f64() * 1e3
            }
            Timing::Timestamps { queries, resolved, read, period_ns } => {
                encoder.write_timestamp(queries, 0);
                work(&mut encoder);
                encoder.write_timestamp(queries, 1);
                encoder.resolve_query_set(queries, 0..2, resolved, 0);
                encoder.copy_buffer_to_buffer(resolved, 0, read, 0, 16);
                self.queue.submit([encoder.finish()]);
                read.map_async(wgpu::MapMode::Read, .., |r| r.expect("map"));
                self.device.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
                let ticks: Vec<u64> = read
                    .get_mapped_range(..)
                    .chunks_exact(8)
                    .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
                    .collect();
                read.unmap();
                ticks[1].saturating_sub(ticks[0]) as f64 * period_ns * 1e-6
            }
        }
    }

    /// As [`Self::with_trace_shader`], NLST's segments from the BVH walk alone.
    pub fn walking(trace_source: String) -> Gpu {
        Gpu { raster_starts: false, ..Self::with_trace_shader(trace_source) }
    }

    /// The tracer of the pixels whose ray the raster decides.
    fn decided(&self) -> &wgpu::ComputePipeline {
        self.decided.get_or_init(|| {
            compile(&self.device, &self.trace_layout, self.trace_source.clone(), "trace_decided", &self.adapter)
        })
    }

    /// The pipeline of `params.method` (the baselines' compiled on first use).
    fn pipeline(&self, params: &GpuTraceParams) -> &wgpu::ComputePipeline {
        use bevy_nlst::nlst::gpu::trace_method::{INVERSE, REDUCED};
        if params.method == INVERSE || params.method == REDUCED {
            self.baseline.get_or_init(|| {
                let layout = self.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                    label: None,
                    bind_group_layouts: &[
                        Some(&self.object_layout),
                        Some(&self.view_layout),
                        Some(&self.raster.starts_layout),
                    ],
                    immediate_size: 0,
                });
                compile(&self.device, &layout, bevy_nlst::shaders::baseline_trace_shader(), "trace_main", &self.adapter)
            })
        } else {
            &self.pipeline
        }
    }

    fn buffer(&self, contents: &[u8], usage: wgpu::BufferUsages) -> wgpu::Buffer {
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: None, contents, usage })
    }

    /// Deforms the object's hull on the GPU (its rest vertices by its stack,
    /// the BVH refit), then traces every pixel of `params.size`.
    pub fn trace(&self, object: &GpuObject, params: &GpuTraceParams) -> Vec<GpuPixel> {
        self.trace_with_hull(object, params).0
    }

    /// As [`Self::trace`], also returning the GPU's deformed hull: per vertex
    /// `(x, y, z, finite)`, then per BVH node its box corners.
    pub fn trace_with_hull(&self, object: &GpuObject, params: &GpuTraceParams) -> (Vec<GpuPixel>, Vec<[f32; 4]>) {
        self.run(object, params, 0, STAGE_ALL).0
    }

    /// GPU time of the trace dispatch alone, in ms: the median of `repeats`
    /// submissions, each alone and waited for ([`Self::timing`]: timestamp
    /// queries on a GPU, the wall clock on lavapipe, whose timestamps do not
    /// bracket compute work). The hull update runs once before.
    pub fn time_trace(&self, object: &GpuObject, params: &GpuTraceParams, repeats: usize) -> f64 {
        self.run(object, params, repeats, STAGE_ALL).1
    }

    /// [`Self::time_trace`] of some of the pass's stages (STAGE_*) alone,
    /// each round on the buffers the whole pass left.
    pub fn time_trace_stages(&self, object: &GpuObject, params: &GpuTraceParams, repeats: usize, stages: u32) -> f64 {
        self.run(object, params, repeats, stages).1
    }

    fn run(
        &self,
        object: &GpuObject,
        params: &GpuTraceParams,
        repeats: usize,
        stages: u32,
    ) -> ((Vec<GpuPixel>, Vec<[f32; 4]>), f64) {
        let n = (params.size[0] * params.size[1]) as u64;
        let storage = wgpu::BufferUsages::STORAGE;
        let uniform = wgpu::BufferUsages::UNIFORM;
        let words = self.buffer(&u32_bytes(&object.words), storage);
        let floats = self.buffer(&f32_bytes(&object.floats), storage);
        let layout = self.buffer(&u32_bytes(&object.layout.to_words()), uniform);
        let layer_uniform = self.buffer(&f32_bytes(&object.layer_uniform()), uniform);
        let deformed_bytes = 16 * object.deformed_len() as u64;
        let deformed = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("deformed"),
            size: deformed_bytes,
            usage: storage | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        // The rasterised hull gives NLST's first segments in perspective views
        // of deformed objects, as in the plugin.
        let mut params = *params;
        let rasterised = self.raster_starts
            && params.method == bevy_nlst::nlst::gpu::trace_method::NLST
            && params.orthographic == 0
            && object.deformer_kinds() != 0;
        params.raster_starts = rasterised as u32;
        let params = &params;
        let uniforms = self.buffer(&u32_bytes(&params.to_words()), uniform);
        let mut encoder = self.device.create_command_encoder(&Default::default());
        let g0_update = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &self.object_layout,
            entries: &[&words, &floats, &layout, &deformed, &layer_uniform]
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
                .collect::<Vec<_>>(),
        });
        for (update, count) in [
            (&self.deform_vertices[object.layers_in_uniform() as usize], object.layout.hull_vertex_count),
            (&self.refit_chunks, object.refit_chunks()),
            (&self.refit_nodes, object.layout.bvh_node_count),
        ] {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            pass.set_pipeline(update);
            pass.set_bind_group(0, &g0_update, &[]);
            pass.dispatch_workgroups(count.div_ceil(64).max(1), 1, 1);
        }
        // The whole image is one rectangle, or the object's screen rectangle
        // from the bounds the GPU just deformed (the BVH's root box).
        let mut rect_words = [0, 0, params.size[0], params.size[1]];
        if self.in_screen_rect {
            let root = 16 * object.layout.hull_vertex_count as u64;
            let bounds = self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("bounds read"),
                size: 32,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            encoder.copy_buffer_to_buffer(&deformed, root, &bounds, 0, 32);
            self.queue.submit([encoder.finish()]);
            bounds.map_async(wgpu::MapMode::Read, .., |r| r.expect("map"));
            self.device.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
            let f: Vec<f32> = bounds
                .get_mapped_range(..)
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            rect_words = screen_rect(params, [f[0], f[1], f[2]], [f[4], f[5], f[6]]);
            encoder = self.device.create_command_encoder(&Default::default());
        }
        let rect = self.buffer(&u32_bytes(&rect_words), storage);
        let out_usage = storage | wgpu::BufferUsages::COPY_SRC;
        let make = |label, size: u64| {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: out_usage,
                mapped_at_creation: false,
            })
        };
        let (hit, info, owner) = (make("hit", n * 16), make("info", n * 16), make("owner", n * 8));
        let rest = make("rest", n * 16);
        let read = |label, size: u64| {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let pipeline = self.pipeline(params);
        let (hit_read, info_read, hull_read) =
            (read("hit read", n * 16), read("info read", n * 16), read("hull read", deformed_bytes));
        let rest_read = read("rest read", n * 16);
        let list_bytes = 4 * bevy_nlst::nlst::gpu::pixel_list_words(params.size[0].max(1), params.size[1].max(1));
        let list_read = read("list read", list_bytes);
        let group = |layout: &wgpu::BindGroupLayout, buffers: &[&wgpu::Buffer]| {
            let entries: Vec<wgpu::BindGroupEntry> = buffers
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
                .collect();
            self.device.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout, entries: &entries })
        };
        let g0 = g0_update;
        let g1 = group(&self.view_layout, &[&uniforms, &hit, &info, &owner, &rect, &rest]);
        // Kept targets: one trace at a time uses them.
        let mut kept = self.reuse_raster_targets.then(|| self.raster_targets.lock().expect("raster targets"));
        let fresh;
        let targets = match kept.as_deref_mut() {
            Some(kept) => {
                if kept.as_ref().is_none_or(|t| t.size != params.size) {
                    *kept = Some(self.raster.targets(&self.device, params.size));
                }
                kept.as_ref().expect("just made")
            }
            None => {
                fresh = self.raster.targets(&self.device, params.size);
                &fresh
            }
        };
        // `stages`: which of the pass's stages to encode (STAGE_*), so each
        // can be timed alone on the buffers a whole pass left.
        let trace_pass = |encoder: &mut wgpu::CommandEncoder, stages: u32| {
            if rasterised && stages & STAGE_RASTER != 0 {
                let triangles = object.layout.hull_triangle_count;
                self.raster.encode(
                    &self.device,
                    encoder,
                    targets,
                    &words,
                    &layout,
                    &deformed,
                    &uniforms,
                    &rect,
                    &g1,
                    triangles,
                    [rect_words[2], rect_words[3]],
                );
            }
            // Over the rectangle, or (`Some(offset)`) over a list's indirect dispatch.
            let trace = |encoder: &mut wgpu::CommandEncoder, pipeline: &wgpu::ComputePipeline, list: Option<u64>| {
                let mut pass = encoder.begin_compute_pass(&Default::default());
                pass.set_pipeline(pipeline);
                pass.set_bind_group(0, &g0, &[]);
                pass.set_bind_group(1, &g1, &[]);
                pass.set_bind_group(2, &targets.starts, &[]);
                match list {
                    Some(offset) => pass.dispatch_workgroups_indirect(&targets.list_args, offset),
                    None => pass.dispatch_workgroups(rect_words[2].div_ceil(8), rect_words[3].div_ceil(8), 1),
                }
            };
            if rasterised {
                // Over the pixels the raster covers, as in the plugin: the
                // decided ones without the walk, then the others.
                if stages & STAGE_DECIDED != 0 {
                    trace(encoder, self.decided(), Some(0));
                }
                if stages & STAGE_RASTER != 0 {
                    self.raster.write_dispatch(encoder, targets, &g1);
                }
                if stages & STAGE_TRACE != 0 {
                    trace(encoder, pipeline, Some(hull_raster::WALK_ARGS));
                }
            } else if stages & STAGE_TRACE != 0 {
                trace(encoder, pipeline, None);
            }
        };
        trace_pass(&mut encoder, STAGE_ALL);
        encoder.copy_buffer_to_buffer(&hit, 0, &hit_read, 0, n * 16);
        encoder.copy_buffer_to_buffer(&info, 0, &info_read, 0, n * 16);
        encoder.copy_buffer_to_buffer(&deformed, 0, &hull_read, 0, deformed_bytes);
        encoder.copy_buffer_to_buffer(&rest, 0, &rest_read, 0, n * 16);
        encoder.copy_buffer_to_buffer(&targets.list, 0, &list_read, 0, list_bytes);
        self.queue.submit([encoder.finish()]);
        for b in [&hit_read, &info_read, &hull_read, &rest_read, &list_read] {
            b.map_async(wgpu::MapMode::Read, .., |r| r.expect("map"));
        }
        self.device.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
        let words_of = |b: &wgpu::Buffer| -> Vec<u32> {
            b.get_mapped_range(..).chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
        };
        let (h, i, r) = (words_of(&hit_read), words_of(&info_read), words_of(&rest_read));
        let listed_decided = if rasterised {
            decided_list_pixels(&words_of(&list_read), params.size, rect_words)
        } else {
            vec![false; n as usize]
        };
        let hull = words_of(&hull_read).chunks_exact(4).map(|c| [0, 1, 2, 3].map(|k| f32::from_bits(c[k]))).collect();
        let times: Vec<f64> = (0..repeats).map(|_| self.timed(|encoder| trace_pass(encoder, stages))).collect();
        let pixels = (0..n as usize)
            .map(|k| GpuPixel {
                t: f32::from_bits(h[4 * k]),
                normal: [f32::from_bits(h[4 * k + 1]), f32::from_bits(h[4 * k + 2]), f32::from_bits(h[4 * k + 3])],
                outcome: i[4 * k] & 0xff,
                segment: (i[4 * k] >> 8) & 0xffff,
                forced: i[4 * k] & INFO_FORCED_BIT != 0,
                rasterised: i[4 * k] & INFO_RASTER_BIT != 0,
                decided: i[4 * k] & INFO_DECIDED_BIT != 0,
                listed_decided: listed_decided[k],
                fringe: i[4 * k] & INFO_FRINGE_BIT != 0,
                steps: i[4 * k + 1],
                sdf_evals: i[4 * k + 2],
                jac_evals: i[4 * k + 3],
                // Written where the params ask, for hits; w = 1 then (the buffer starts zeroed).
                rest: (f32::from_bits(r[4 * k + 3]) == 1.0).then(|| [0, 1, 2].map(|c| f32::from_bits(r[4 * k + c]))),
            })
            .collect();
        ((pixels, hull), bevy_nlst::nlst::bench::median(times))
    }

    /// GPU time of a standalone shader (entry `main`, one invocation per pixel
    /// in 8×8 workgroups, bindings: the params uniform and one output buffer),
    /// timed as [`Self::time_trace`] times the tracer.
    pub fn time_shader(&self, source: &str, constants: &[(&str, f64)], params: &GpuTraceParams, repeats: usize) -> f64 {
        let module = device::shader_module(&self.device, "standalone", source.to_string());
        let pipeline = self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("standalone"),
            layout: None,
            module: &module,
            entry_point: Some("main"),
            compilation_options: wgpu::PipelineCompilationOptions { constants, ..Default::default() },
            cache: None,
        });
        let n = (params.size[0] * params.size[1]) as u64;
        let uniforms = self.buffer(&u32_bytes(&params.to_words()), wgpu::BufferUsages::UNIFORM);
        let out = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("standalone out"),
            size: n * 16,
            usage: wgpu::BufferUsages::STORAGE,
            mapped_at_creation: false,
        });
        let group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pipeline.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: uniforms.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: out.as_entire_binding() },
            ],
        });
        // The first submission compiles (lavapipe compiles lazily): not timed.
        let times: Vec<f64> = (0..=repeats)
            .map(|_| {
                self.timed(|encoder| {
                    let mut pass = encoder.begin_compute_pass(&Default::default());
                    pass.set_pipeline(&pipeline);
                    pass.set_bind_group(0, &group, &[]);
                    pass.dispatch_workgroups(params.size[0].div_ceil(8), params.size[1].div_ceil(8), 1);
                })
            })
            .collect();
        bevy_nlst::nlst::bench::median(times[1..].to_vec())
    }
}

/// Which pixels of a view `size` the decided list holds (pixel_lists.wgsl):
/// the bits of the words of the blocks it lists, blocks of the rectangle
/// `rect` (origin.xy, extent.xy).
fn decided_list_pixels(list: &[u32], size: [u32; 2], rect: [u32; 4]) -> Vec<bool> {
    let blocks_start = bevy_nlst::nlst::gpu::pixel_list_blocks_start(size[0].max(1), size[1].max(1)) as usize;
    let across = rect[2].div_ceil(4);
    let mut listed = vec![false; (size[0] * size[1]) as usize];
    for &block in &list[2..2 + list[0] as usize] {
        let word = list[blocks_start + block as usize];
        for bit in (0..8).filter(|bit| word & (1 << bit) != 0) {
            let x = rect[0] + (block % across) * 4 + bit % 4;
            let y = rect[1] + (block / across) * 2 + bit / 4;
            listed[(y * size[0] + x) as usize] = true;
        }
    }
    listed
}

/// An object's screen rectangle (origin.xy, extent.xy) from its bounds in
/// object space, as the plugin's `rects.wgsl` computes it: the eight corners
/// projected; a box reaching behind the camera covers the view; an empty box
/// or rectangle is `[0; 4]`. The corners reach clip space as
/// `hull_raster.wgsl` takes vertices there (from the eye, through the view's
/// basis and `clip_from_view`): these parameters leave `clip_from_world` to
/// the plugin.
pub fn screen_rect(params: &GpuTraceParams, lo: [f32; 3], hi: [f32; 3]) -> [u32; 4] {
    use bevy_nlst::nlst::glam::{Mat4, Vec2, Vec3};
    if (0..3).any(|k| lo[k] > hi[k]) {
        return [0; 4];
    }
    let world_from_object = Mat4::from_cols_array(&params.world_from_object);
    let clip_from_view = Mat4::from_cols_array(&params.clip_from_view);
    let (right, up, forward) = (Vec3::from(params.right), Vec3::from(params.up), Vec3::from(params.forward));
    let eye = Vec3::from(params.eye_object);
    let (mut ndc_lo, mut ndc_hi) = (Vec2::splat(3.4e38), Vec2::splat(-3.4e38));
    for c in 0..8 {
        let pick = |k: usize| if c & (1 << k) != 0 { hi[k] } else { lo[k] };
        let w = world_from_object.transform_vector3(Vec3::new(pick(0), pick(1), pick(2)) - eye);
        let clip = clip_from_view * Vec3::new(w.dot(right), w.dot(up), -w.dot(forward)).extend(1.0);
        // NaN counts as behind the camera, as in rects.wgsl.
        if clip.w.is_nan() || clip.w <= 1e-6 {
            return [0, 0, params.size[0], params.size[1]];
        }
        let ndc = clip.truncate().truncate() / clip.w;
        ndc_lo = ndc_lo.min(ndc);
        ndc_hi = ndc_hi.max(ndc);
    }
    let s = Vec2::new(params.size[0] as f32, params.size[1] as f32);
    let x0 = ((ndc_lo.x * 0.5 + 0.5) * s.x).floor().clamp(0.0, s.x);
    let x1 = ((ndc_hi.x * 0.5 + 0.5) * s.x).ceil().clamp(0.0, s.x);
    let y0 = ((0.5 - ndc_hi.y * 0.5) * s.y).floor().clamp(0.0, s.y);
    let y1 = ((0.5 - ndc_lo.y * 0.5) * s.y).ceil().clamp(0.0, s.y);
    let positive = |v: f32| v > 0.0;
    if !(positive(x1 - x0) && positive(y1 - y0)) {
        return [0; 4];
    }
    [x0 as u32, y0 as u32, (x1 - x0) as u32, (y1 - y0) as u32]
}

/// Compiles one entry point (lavapipe: minutes cold for a tracer, then Mesa's disk cache).
fn compile(
    device: &wgpu::Device,
    layout: &wgpu::PipelineLayout,
    source: String,
    entry: &str,
    adapter: &str,
) -> wgpu::ComputePipeline {
    let start = std::time::Instant::now();
    let module = device::shader_module(device, entry, source);
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(entry),
        layout: Some(layout),
        module: &module,
        entry_point: Some(entry),
        compilation_options: Default::default(),
        cache: None,
    });
    println!("{entry} compiled in {:.1} s on {adapter}", start.elapsed().as_secs_f64());
    pipeline
}

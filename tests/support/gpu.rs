//! A headless wgpu device (lavapipe in CI) running the plugin's tracing shader
//! on an encoded object: the GPU side of the GPU–CPU parity tests.

use bevy_nlst::nlst::gpu::{GpuObject, GpuTraceParams, f32_bytes, u32_bytes};
use futures_lite::future::block_on;
use wgpu::util::DeviceExt;

pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub adapter: String,
    pipeline: wgpu::ComputePipeline,
    baseline: std::sync::OnceLock<wgpu::ComputePipeline>,
}

/// What the shader wrote for one pixel.
#[derive(Clone, Copy, Debug)]
pub struct GpuPixel {
    pub t: f32,
    pub normal: [f32; 3],
    pub outcome: u32,
    pub segment: u32,
    pub steps: u32,
    pub sdf_evals: u32,
    pub jac_evals: u32,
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
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = wgpu::Backends::VULKAN;
        let instance = wgpu::Instance::new(desc);
        let adapter = block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
            .expect("no Vulkan adapter: install Debian's mesa-vulkan-drivers (lavapipe)");
        let name = adapter.get_info().name;
        let (device, queue) = block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("nlst parity"),
            required_limits: adapter.limits(),
            ..Default::default()
        }))
        .expect("device");
        let pipeline = compile(&device, bevy_nlst::shaders::trace_shader(), &name);
        Gpu { device, queue, adapter: name, pipeline, baseline: Default::default() }
    }

    /// The pipeline of `params.method` (the baselines' compiled on first use).
    fn pipeline(&self, params: &GpuTraceParams) -> &wgpu::ComputePipeline {
        use bevy_nlst::nlst::gpu::trace_method::{INVERSE, REDUCED};
        if params.method == INVERSE || params.method == REDUCED {
            self.baseline
                .get_or_init(|| compile(&self.device, bevy_nlst::shaders::baseline_trace_shader(), &self.adapter))
        } else {
            &self.pipeline
        }
    }

    fn buffer(&self, contents: &[u8], usage: wgpu::BufferUsages) -> wgpu::Buffer {
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: None, contents, usage })
    }

    /// Traces every pixel of `params.size` on the GPU.
    pub fn trace(&self, object: &GpuObject, params: &GpuTraceParams) -> Vec<GpuPixel> {
        let n = (params.size[0] * params.size[1]) as u64;
        let storage = wgpu::BufferUsages::STORAGE;
        let uniform = wgpu::BufferUsages::UNIFORM;
        let words = self.buffer(&u32_bytes(&object.words), storage);
        let floats = self.buffer(&f32_bytes(&object.floats), storage);
        let layout = self.buffer(&u32_bytes(&object.layout.to_words()), uniform);
        let uniforms = self.buffer(&u32_bytes(&params.to_words()), uniform);
        let out_usage = storage | wgpu::BufferUsages::COPY_SRC;
        let make = |label| {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: n * 16,
                usage: out_usage,
                mapped_at_creation: false,
            })
        };
        let (hit, info) = (make("hit"), make("info"));
        let read = |label| {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: n * 16,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let pipeline = self.pipeline(params);
        let (hit_read, info_read) = (read("hit read"), read("info read"));
        let group = |index: u32, buffers: &[&wgpu::Buffer]| {
            let entries: Vec<wgpu::BindGroupEntry> = buffers
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
                .collect();
            self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: None,
                layout: &pipeline.get_bind_group_layout(index),
                entries: &entries,
            })
        };
        let g0 = group(0, &[&words, &floats, &layout]);
        let g1 = group(1, &[&uniforms, &hit, &info]);
        let mut encoder = self.device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, &g0, &[]);
            pass.set_bind_group(1, &g1, &[]);
            pass.dispatch_workgroups(params.extent[0].div_ceil(8), params.extent[1].div_ceil(8), 1);
        }
        encoder.copy_buffer_to_buffer(&hit, 0, &hit_read, 0, n * 16);
        encoder.copy_buffer_to_buffer(&info, 0, &info_read, 0, n * 16);
        self.queue.submit([encoder.finish()]);
        for b in [&hit_read, &info_read] {
            b.map_async(wgpu::MapMode::Read, .., |r| r.expect("map"));
        }
        self.device.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
        let words_of = |b: &wgpu::Buffer| -> Vec<u32> {
            b.get_mapped_range(..).chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
        };
        let (h, i) = (words_of(&hit_read), words_of(&info_read));
        (0..n as usize)
            .map(|k| GpuPixel {
                t: f32::from_bits(h[4 * k]),
                normal: [f32::from_bits(h[4 * k + 1]), f32::from_bits(h[4 * k + 2]), f32::from_bits(h[4 * k + 3])],
                outcome: i[4 * k] & 0xff,
                segment: i[4 * k] >> 8,
                steps: i[4 * k + 1],
                sdf_evals: i[4 * k + 2],
                jac_evals: i[4 * k + 3],
            })
            .collect()
    }
}

/// Compiles one tracing shader (lavapipe: minutes cold, then Mesa's disk cache).
fn compile(device: &wgpu::Device, source: String, adapter: &str) -> wgpu::ComputePipeline {
    let start = std::time::Instant::now();
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("nlst trace"),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("nlst trace"),
        layout: None,
        module: &module,
        entry_point: Some("trace_main"),
        compilation_options: Default::default(),
        cache: None,
    });
    println!("tracing shader compiled in {:.1} s on {adapter}", start.elapsed().as_secs_f64());
    pipeline
}

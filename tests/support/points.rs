//! A headless wgpu device evaluating an encoded object's SDF and deformer
//! stack at points, with the shaders' own functions: the GPU side of the
//! per-operation differential tests (tests/every_op.rs).

use bevy_nlst::nlst::gpu::{GpuObject, f32_bytes, u32_bytes};
use wgpu::util::DeviceExt;

use super::gpu::device::{compute_entry, shader_module, storage, uniform, vulkan_device};

pub struct GpuPoints {
    device: wgpu::Device,
    queue: wgpu::Queue,
    layout: wgpu::BindGroupLayout,
    sdf: wgpu::ComputePipeline,
    deform: wgpu::ComputePipeline,
    /// `deform_points` reading the layer floats from the layer uniform.
    deform_uniform: wgpu::ComputePipeline,
    pipeline_layout: wgpu::PipelineLayout,
}

/// The SDF at a point: value and gradient.
pub struct SdfAt {
    pub value: f32,
    pub gradient: [f32; 3],
}

/// The deformation at a point: `D(x)` and `J`'s columns.
pub struct DeformAt {
    pub position: [f32; 3],
    pub jacobian: [[f32; 3]; 3],
}

impl GpuPoints {
    pub fn shared() -> &'static GpuPoints {
        static POINTS: std::sync::OnceLock<GpuPoints> = std::sync::OnceLock::new();
        POINTS.get_or_init(GpuPoints::new)
    }

    fn new() -> GpuPoints {
        let (device, queue, _) = vulkan_device("nlst every_op");
        let entries: Vec<wgpu::BindGroupLayoutEntry> =
            [storage(true), storage(true), uniform(), storage(false), uniform()]
                .into_iter()
                .enumerate()
                .map(|(i, ty)| compute_entry(i as u32, ty))
                .collect();
        let layout =
            device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: None, entries: &entries });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: None,
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        // Every shared module, so the SDF interpreter, the gradient and the
        // deformers are the tracers' own; then the two entry points.
        // With the layer floats from storage, and from the layer uniform.
        let module = |uniform: bool| {
            let key = if uniform { u32::MAX } else { !bevy_nlst::nlst::gpu::LAYERS_IN_UNIFORM_BIT };
            let mut source = bevy_nlst::shaders::compose_for(bevy_nlst::shaders::MODULES.len(), key);
            source.push_str(include_str!("sdf_points.wgsl"));
            source.push_str(include_str!("deform_points.wgsl"));
            shader_module(&device, "points", source)
        };
        let (from_storage, from_uniform) = (module(false), module(true));
        let pipeline = |module: &wgpu::ShaderModule, entry: &str| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pipeline_layout),
                module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let (sdf, deform) = (pipeline(&from_storage, "sdf_points"), pipeline(&from_storage, "deform_points"));
        let deform_uniform = pipeline(&from_uniform, "deform_points");
        GpuPoints { device, queue, layout, sdf, deform, deform_uniform, pipeline_layout }
    }

    /// Runs `pipeline` over `inputs` (one vec4 each) with `outputs` vec4s per input.
    fn run(
        &self,
        object: &GpuObject,
        pipeline: &wgpu::ComputePipeline,
        inputs: &[[f32; 4]],
        outputs: usize,
    ) -> Vec<[f32; 4]> {
        let storage = wgpu::BufferUsages::STORAGE;
        let init = |contents: &[u8], usage| {
            self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: None, contents, usage })
        };
        let words = init(&u32_bytes(&object.words), storage);
        let floats = init(&f32_bytes(&object.floats), storage);
        let layout = init(&u32_bytes(&object.layout.to_words()), wgpu::BufferUsages::UNIFORM);
        let layer_uniform = init(&f32_bytes(&object.layer_uniform()), wgpu::BufferUsages::UNIFORM);
        let mut data: Vec<f32> = inputs.iter().flatten().copied().collect();
        data.resize(inputs.len() * 4 * (1 + outputs), f32::NAN);
        let bytes = (data.len() * 4) as u64;
        let points = init(&f32_bytes(&data), storage | wgpu::BufferUsages::COPY_SRC);
        let read = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let entries: Vec<wgpu::BindGroupEntry> = [&words, &floats, &layout, &points, &layer_uniform]
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
            .collect();
        let group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &self.layout,
            entries: &entries,
        });
        let mut encoder = self.device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, &group, &[]);
            pass.dispatch_workgroups((inputs.len() as u32).div_ceil(64), 1, 1);
        }
        encoder.copy_buffer_to_buffer(&points, 0, &read, 0, bytes);
        self.queue.submit([encoder.finish()]);
        read.map_async(wgpu::MapMode::Read, .., |r| r.expect("map"));
        self.device.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
        let values: Vec<f32> =
            read.get_mapped_range(..).chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        values[inputs.len() * 4..].chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect()
    }

    /// The object's SDF and its gradient (stencil step `h`) at each point.
    pub fn sdf(&self, object: &GpuObject, points: &[[f32; 3]], h: f32) -> Vec<SdfAt> {
        let inputs: Vec<[f32; 4]> = points.iter().map(|p| [p[0], p[1], p[2], h]).collect();
        self.run(object, &self.sdf, &inputs, 1)
            .into_iter()
            .map(|v| SdfAt { value: v[0], gradient: [v[1], v[2], v[3]] })
            .collect()
    }

    /// The object's deformer stack and its Jacobian at each point, the layer
    /// floats read from the object's storage buffer.
    pub fn deform(&self, object: &GpuObject, points: &[[f32; 3]]) -> Vec<DeformAt> {
        self.deform_by(&self.deform, object, points)
    }

    /// As [`Self::deform`], the layer floats read from the layer uniform
    /// (as the tracers read them); `None` where they do not fit it.
    pub fn deform_from_uniform(&self, object: &GpuObject, points: &[[f32; 3]]) -> Option<Vec<DeformAt>> {
        object.layers_in_uniform().then(|| self.deform_by(&self.deform_uniform, object, points))
    }

    /// As [`Self::deform_from_uniform`], by the object's specialised tracer's
    /// own `deform` (its stack written out, `nlst::gpu::specialised_stack_wgsl`):
    /// one shader compiled per call.
    pub fn deform_specialised(&self, object: &GpuObject, points: &[[f32; 3]]) -> Vec<DeformAt> {
        assert!(object.layers_in_uniform(), "the specialised tracers read these layers from the uniform");
        let mut source = bevy_nlst::shaders::specialised_trace_shader_for(object).expect("a valid object");
        source.push_str(include_str!("deform_points.wgsl"));
        let module = shader_module(&self.device, "points, stack written out", source);
        let pipeline = self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("deform_points written out"),
            layout: Some(&self.pipeline_layout),
            module: &module,
            entry_point: Some("deform_points"),
            compilation_options: Default::default(),
            cache: None,
        });
        self.deform_by(&pipeline, object, points)
    }

    fn deform_by(&self, pipeline: &wgpu::ComputePipeline, object: &GpuObject, points: &[[f32; 3]]) -> Vec<DeformAt> {
        let inputs: Vec<[f32; 4]> = points.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
        self.run(object, pipeline, &inputs, 4)
            .chunks_exact(4)
            .map(|c| DeformAt {
                position: [c[0][0], c[0][1], c[0][2]],
                jacobian: [1, 2, 3].map(|k| [c[k][0], c[k][1], c[k][2]]),
            })
            .collect()
    }
}

//! Where to deform hulls: the CPU (what the plugin does) or a compute pass?
//! Times, for the hulls of the core's scenes, the CPU update (deform, subdivide,
//! BVH), the CPU deformation of the vertices alone, and the same deformation in
//! a compute pass on the GPU (wgpu; lavapipe in CI), including the readback the
//! CPU-side subdivision and BVH would need. Prints a table.
//!
//! ```sh
//! cargo run --example hull_update
//! ```

use std::time::Instant;

use futures_lite::future::block_on;
use nlst::deform::Deformation;
use nlst::gpu::{GpuObject, f32_bytes, u32_bytes};
use nlst::hull::DeformedHull;
use nlst::scene::Scene;
use rayon::prelude::*;
use wgpu::util::DeviceExt;

const RUNS: usize = 7;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time(mut f: impl FnMut()) -> f64 {
    median(
        (0..RUNS)
            .map(|_| {
                let start = Instant::now();
                f();
                start.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    )
}

fn entries<'a>(buffers: &[&'a wgpu::Buffer]) -> Vec<wgpu::BindGroupEntry<'a>> {
    buffers
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
        .collect()
}

fn main() {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = wgpu::Backends::VULKAN;
    let instance = wgpu::Instance::new(desc);
    let adapter = block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
        .expect("a Vulkan adapter (lavapipe: mesa-vulkan-drivers)");
    let (device, queue) = block_on(
        adapter.request_device(&wgpu::DeviceDescriptor { required_limits: adapter.limits(), ..Default::default() }),
    )
    .expect("device");
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("deform_points"),
        source: wgpu::ShaderSource::Wgsl(bevy_nlst::shaders::deform_points_shader().into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: None,
        layout: None,
        module: &module,
        entry_point: Some("deform_points"),
        compilation_options: Default::default(),
        cache: None,
    });
    println!("adapter: {}", adapter.get_info().name);
    println!(
        "| scene | rest vertices | CPU full update ms (deform, subdivide, BVH, encode) | CPU deform vertices ms | GPU deform vertices + readback ms |"
    );
    println!("|---|---|---|---|---|");
    for name in ["twisted_bar", "grabbed_sphere", "pinched_torus", "lbs_chain", "ffd_box", "layered_stack", "reentry"] {
        let scene = Scene::load(format!("{}/crates/nlst/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR")))
            .unwrap()
            .prepare()
            .unwrap();
        let stack = &scene.scene.deformations;
        let full = time(|| {
            let hull = DeformedHull::new(&scene.rest_hull, stack, &scene.scene.hull);
            std::hint::black_box(GpuObject::encode(&scene.sdf, stack, &hull));
        });
        let rest = &scene.rest_hull.positions;
        let cpu = time(|| {
            std::hint::black_box(rest.par_iter().map(|&p| stack.apply(p)).collect::<Vec<_>>());
        });
        // The rest hull (unsubdivided) as the GPU's input.
        let undivided = DeformedHull::new(
            &scene.rest_hull,
            stack,
            &nlst::hull::HullSettings { max_levels: 0, ..Default::default() },
        );
        let object = GpuObject::encode(&scene.sdf, stack, &undivided);
        let floats = f32_bytes(&object.floats);
        let init = |contents: &[u8], usage| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: None, contents, usage })
        };
        let words = init(&u32_bytes(&object.words), wgpu::BufferUsages::STORAGE);
        let floats = init(&floats, wgpu::BufferUsages::STORAGE);
        let layout = init(&u32_bytes(&object.layout.to_words()), wgpu::BufferUsages::UNIFORM);
        let size = (rest.len() * 16) as u64;
        let out = device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let read = device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let g0 = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries(&[&words, &floats, &layout]),
        });
        let g1 = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pipeline.get_bind_group_layout(1),
            entries: &entries(&[&out]),
        });
        let mut check = Vec::new();
        let gpu = time(|| {
            let mut encoder = device.create_command_encoder(&Default::default());
            {
                let mut pass = encoder.begin_compute_pass(&Default::default());
                pass.set_pipeline(&pipeline);
                pass.set_bind_group(0, &g0, &[]);
                pass.set_bind_group(1, &g1, &[]);
                pass.dispatch_workgroups((rest.len() as u32).div_ceil(64), 1, 1);
            }
            encoder.copy_buffer_to_buffer(&out, 0, &read, 0, size);
            queue.submit([encoder.finish()]);
            read.map_async(wgpu::MapMode::Read, .., |r| r.expect("map"));
            device.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
            check = read
                .get_mapped_range(..)
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            read.unmap();
        });
        // The GPU agrees with the CPU on every vertex.
        let worst = rest
            .iter()
            .enumerate()
            .map(|(i, &p)| (stack.apply(p).as_vec3() - nlst::glam::Vec3::from_slice(&check[4 * i..4 * i + 3])).length())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-3 * scene.object_size() as f32, "{name}: GPU and CPU vertices differ by {worst}");
        println!("| {name} | {} | {full:.2} | {cpu:.3} | {gpu:.3} |", rest.len());
    }
}

//! The headless wgpu device of the GPU tests (the first Vulkan adapter:
//! lavapipe on a machine without a GPU) and the binding types they use.

use futures_lite::future::block_on;

/// A device and queue on the first Vulkan adapter, and the adapter's name; a
/// panic that says what to install where there is none.
pub fn vulkan_device(label: &str) -> (wgpu::Device, wgpu::Queue, String) {
    let (device, queue, info) = vulkan_device_info(label);
    (device, queue, info.name)
}

/// As [`vulkan_device`], with the adapter's whole description. The device
/// has timestamp queries between passes where the adapter offers them (the
/// benchmarks' timing on a GPU, [`crate::gpu::Gpu`]).
pub fn vulkan_device_info(label: &str) -> (wgpu::Device, wgpu::Queue, wgpu::AdapterInfo) {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = wgpu::Backends::VULKAN;
    let instance = wgpu::Instance::new(desc);
    let adapter = block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
        .expect("no Vulkan adapter: install Debian's mesa-vulkan-drivers (lavapipe)");
    let timestamps = wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS;
    let (device, queue) = block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some(label),
        required_features: adapter.features() & timestamps,
        required_limits: adapter.limits(),
        ..Default::default()
    }))
    .expect("device");
    (device, queue, adapter.get_info())
}

/// A storage buffer binding.
pub fn storage(read_only: bool) -> wgpu::BindingType {
    wgpu::BindingType::Buffer {
        ty: wgpu::BufferBindingType::Storage { read_only },
        has_dynamic_offset: false,
        min_binding_size: None,
    }
}

/// A uniform buffer binding.
pub fn uniform() -> wgpu::BindingType {
    wgpu::BindingType::Buffer {
        ty: wgpu::BufferBindingType::Uniform,
        has_dynamic_offset: false,
        min_binding_size: None,
    }
}

/// A compute-stage layout entry.
pub fn compute_entry(binding: u32, ty: wgpu::BindingType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry { binding, visibility: wgpu::ShaderStages::COMPUTE, ty, count: None }
}

/// A WGSL module made as the plugin's shaders are (`src/render/mod.rs`
/// `checked_wgsl`): with wgpu's runtime checks, the bounds clamps and loop
/// bounds naga adds, so that the tests and benchmarks run the code the
/// plugin runs.
pub fn shader_module(device: &wgpu::Device, label: &str, source: String) -> wgpu::ShaderModule {
    device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    })
}

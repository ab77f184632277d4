//! Reading a headless view's prepass back to the main world: each frame,
//! after the main passes, the view's motion vectors (`Rg16Float`) or prepass
//! depth (`Depth32Float`), neither copyable, are copied by a compute pass
//! into a storage buffer behind a header holding the frame's tag, which
//! Bevy's `Readback` brings back (`ReadbackComplete` on the entity that
//! holds the returned buffer's `Readback`).

use bevy::core_pipeline::core_3d::main_transparent_pass_3d;
use bevy::core_pipeline::prepass::ViewPrepassTextures;
use bevy::core_pipeline::schedule::Core3d;
use bevy::prelude::*;
use bevy::render::render_asset::RenderAssets;
use bevy::render::render_resource::*;
use bevy::render::renderer::{RenderContext, RenderDevice, RenderQueue, ViewQuery};
use bevy::render::storage::{GpuShaderBuffer, ShaderBuffer};
use bevy::render::{Extract, ExtractSchedule, RenderApp};

/// Which prepass texture is read.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Read {
    /// Per pixel its motion vector (UV units).
    MotionVectors,
    /// Per pixel its reverse-Z depth (0 where nothing was drawn), as `[depth, 0]`.
    Depth,
}

/// The frame's tag (main world), extracted with the frame: set it before
/// each update to tell the frames apart.
#[derive(Resource, Clone, Copy, Default)]
pub struct FrameTag(pub u32);

#[derive(Resource)]
struct Target(Handle<ShaderBuffer>, Read);

fn shader(read: Read) -> String {
    let (texture, load) = match read {
        Read::MotionVectors => ("texture_2d<f32>", "textureLoad(source, vec2<i32>(id.xy), 0).xy"),
        Read::Depth => ("texture_depth_2d", "vec2<f32>(textureLoad(source, vec2<i32>(id.xy), 0), 0.0)"),
    };
    format!(
        "@group(0) @binding(0) var source: {texture};
@group(0) @binding(1) var<storage, read_write> out: array<vec2<f32>>;
@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {{
    let size = textureDimensions(source);
    if (id.x >= size.x || id.y >= size.y) {{ return; }}
    // After the header (16 bytes).
    out[2u + id.y * size.x + id.x] = {load};
}}"
    )
}

/// Adds the readback of an `n × n` view's prepass texture `read` to an app
/// not yet finished (the render app is reached while it is built). Returns
/// the buffer, for which the caller spawns a `Readback`.
pub fn add(app: &mut App, n: u32, read: Read) -> Handle<ShaderBuffer> {
    let bytes = 16 + 8 * (n * n) as usize;
    let usage = bevy::asset::RenderAssetUsages::RENDER_WORLD;
    let buffer = app.world_mut().resource_mut::<Assets<ShaderBuffer>>().add(ShaderBuffer::with_size(bytes, usage));
    app.init_resource::<FrameTag>();
    let render = app.sub_app_mut(RenderApp);
    render.insert_resource(Target(buffer.clone(), read)).init_resource::<FrameTag>();
    render.add_systems(ExtractSchedule, |tag: Extract<Res<FrameTag>>, mut out: ResMut<FrameTag>| *out = **tag);
    render.add_systems(Core3d, copy_prepass.after(main_transparent_pass_3d));
    buffer
}

#[allow(clippy::too_many_arguments)]
fn copy_prepass(
    view: ViewQuery<&ViewPrepassTextures>,
    target: Res<Target>,
    tag: Res<FrameTag>,
    buffers: Res<RenderAssets<GpuShaderBuffer>>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
    mut pipeline: Local<Option<(BindGroupLayout, ComputePipeline)>>,
    mut ctx: RenderContext,
) {
    let textures = view.into_inner();
    let source = match target.1 {
        Read::MotionVectors => textures.motion_vectors.as_ref(),
        Read::Depth => textures.depth.as_ref(),
    };
    let (Some(source), Some(buffer)) = (source, buffers.get(&target.0)) else { return };
    let (layout, pipeline) = pipeline.get_or_insert_with(|| {
        let sample_type = match target.1 {
            Read::MotionVectors => TextureSampleType::Float { filterable: false },
            Read::Depth => TextureSampleType::Depth,
        };
        let layout = device.create_bind_group_layout(
            "prepass_readback",
            &BindGroupLayoutEntries::sequential(
                ShaderStages::COMPUTE,
                (binding_types::texture_2d(sample_type), binding_types::storage_buffer_sized(false, None)),
            ),
        );
        let module = device.create_and_validate_shader_module(ShaderModuleDescriptor {
            label: Some("prepass_readback"),
            source: ShaderSource::Wgsl(shader(target.1).into()),
        });
        let pipeline_layout = device.create_pipeline_layout(&PipelineLayoutDescriptor {
            label: None,
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_compute_pipeline(&RawComputePipelineDescriptor {
            label: Some("prepass_readback"),
            layout: Some(&pipeline_layout),
            module: &module,
            entry_point: Some("main"),
            compilation_options: default(),
            cache: None,
        });
        (layout, pipeline)
    });
    let bind_group = device.create_bind_group(
        "prepass_readback",
        layout,
        &BindGroupEntries::sequential((&source.texture.default_view, buffer.buffer.as_entire_binding())),
    );
    let header: Vec<u8> = [tag.0, 0, 0, 0].iter().flat_map(|w| w.to_le_bytes()).collect();
    queue.write_buffer(&buffer.buffer, 0, &header);
    let size = source.texture.texture.size();
    let mut pass = ctx.command_encoder().begin_compute_pass(&ComputePassDescriptor::default());
    pass.set_pipeline(pipeline);
    pass.set_bind_group(0, &bind_group, &[]);
    pass.dispatch_workgroups(size.width.div_ceil(8), size.height.div_ceil(8), 1);
}

/// A readback's tag and per-pixel values.
pub fn decode(data: &[u8]) -> (u32, Vec<[f32; 2]>) {
    let f = |i: usize| f32::from_le_bytes(data[4 * i..4 * i + 4].try_into().unwrap());
    let tag = u32::from_le_bytes(data[0..4].try_into().unwrap());
    (tag, (4..data.len() / 4).step_by(2).map(|i| [f(i), f(i + 1)]).collect())
}

/// The frames read back so far: (tag, per-pixel values), in arrival order.
pub type Frames = std::sync::Arc<std::sync::Mutex<Vec<(u32, Vec<[f32; 2]>)>>>;

/// Spawns the `Readback` of `buffer` (from [`add`]) and gathers its frames.
pub fn collect(app: &mut App, buffer: Handle<ShaderBuffer>) -> Frames {
    use bevy::render::gpu_readback::{Readback, ReadbackComplete};
    let frames = Frames::default();
    let sink = frames.clone();
    app.world_mut().spawn(Readback::buffer(buffer)).observe(move |done: On<ReadbackComplete>| {
        sink.lock().unwrap().push(decode(&done.data));
    });
    frames
}

//! Bind group layouts and pipelines: the GPU hull update (deform, refit), the
//! screen rectangles, the trace (compute) and the composite (fullscreen,
//! specialised on the view's format and sample count).

use std::collections::HashMap;
use std::num::NonZeroU64;

use bevy::prelude::*;
use bevy::render::render_resource::binding_types::{
    storage_buffer_read_only_sized, storage_buffer_sized, uniform_buffer_sized,
};
use bevy::render::render_resource::*;
use nlst::gpu::TRACE_PARAMS_BYTES;

use bevy::shader::ShaderDefVal;

use super::NlstShaders;

/// Fields as in `CompositeUniform` of `composite.wgsl`: the view's camera,
/// lights and frame stamp.
#[derive(ShaderType, Clone, Debug, Default)]
pub(crate) struct CompositeUniform {
    pub clip_from_world: Mat4,
    pub eye: Vec3,
    pub exposure: f32,
    pub forward: Vec3,
    pub tan_half_fov: f32,
    pub right: Vec3,
    pub aspect: f32,
    pub up: Vec3,
    pub max_steps: f32,
    pub ambient: Vec4,
    pub size: UVec2,
    pub light_count: u32,
    pub flags: u32,
    pub stamp: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
    pub lights: [super::CompositeLight; super::extract::MAX_LIGHTS],
}

/// Bytes of the composite's uniform, for the layout test against the WGSL.
pub fn composite_uniform_size() -> u64 {
    CompositeUniform::min_size().get()
}

#[derive(Resource)]
pub(crate) struct NlstPipelines {
    pub object_layout: BindGroupLayoutDescriptor,
    pub trace_layout: BindGroupLayoutDescriptor,
    pub rects_layout: BindGroupLayoutDescriptor,
    pub composite_layout: BindGroupLayoutDescriptor,
    /// The NLST tracer per set of deformer kinds (bits `1 << kind`): each
    /// pipeline leaves out the kinds its objects lack. Queued on first use.
    pub traces: HashMap<u32, CachedComputePipelineId>,
    trace_shader: Handle<Shader>,
    /// The inverse-mapping baselines' tracer, queued when first used (it is
    /// only for comparisons, and lavapipe takes minutes to compile a tracer).
    pub baseline_trace: Option<CachedComputePipelineId>,
    pub deform_vertices: CachedComputePipelineId,
    pub refit_nodes: CachedComputePipelineId,
    pub rects: CachedComputePipelineId,
    baseline_shader: Handle<Shader>,
    composite_shader: Handle<Shader>,
}

impl NlstPipelines {
    /// The tracing pipeline for a [`nlst::gpu::trace_method`] value and an
    /// object's deformer kinds, queued on first use.
    pub fn trace_for(&mut self, method: u32, kinds: u32, pipeline_cache: &PipelineCache) -> CachedComputePipelineId {
        use nlst::gpu::trace_method::{INVERSE, REDUCED};
        if method != INVERSE && method != REDUCED {
            let (layouts, shader) = (vec![self.object_layout.clone(), self.trace_layout.clone()], &self.trace_shader);
            return *self.traces.entry(kinds).or_insert_with(|| {
                let shader_defs = nlst::gpu::DEFORMER_KINDS
                    .iter()
                    .filter(|(kind, _)| kinds & (1 << kind) == 0)
                    .map(|(_, name)| ShaderDefVal::from(format!("NLST_NO_{name}")))
                    .collect();
                pipeline_cache.queue_compute_pipeline(ComputePipelineDescriptor {
                    label: Some(format!("nlst_trace_{kinds:02x}").into()),
                    layout: layouts,
                    shader: shader.clone(),
                    shader_defs,
                    entry_point: Some("trace_main".into()),
                    ..default()
                })
            });
        }
        *self.baseline_trace.get_or_insert_with(|| {
            pipeline_cache.queue_compute_pipeline(ComputePipelineDescriptor {
                label: Some("nlst_baseline_trace".into()),
                layout: vec![self.object_layout.clone(), self.trace_layout.clone()],
                shader: self.baseline_shader.clone(),
                entry_point: Some("trace_main".into()),
                ..default()
            })
        })
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) struct CompositeKey {
    pub format: TextureFormat,
    pub samples: u32,
    /// Off only for [`crate::settings::NlstDebugView::OnTop`].
    pub depth_test: bool,
}

pub(crate) fn init_pipelines(mut commands: Commands, shaders: Res<NlstShaders>, pipeline_cache: Res<PipelineCache>) {
    let compute = ShaderStages::COMPUTE;
    // Per object: words, floats, layout, and the deformed hull the GPU writes.
    let object_layout = BindGroupLayoutDescriptor::new(
        "nlst_object_layout",
        &BindGroupLayoutEntries::sequential(
            compute,
            (
                storage_buffer_read_only_sized(false, None),
                storage_buffer_read_only_sized(false, None),
                uniform_buffer_sized(false, None),
                storage_buffer_sized(false, None),
            ),
        ),
    );
    // Per view: one params entry per object (dynamic offset), the shared
    // per-pixel outputs, and the objects' screen rectangles.
    let trace_layout = BindGroupLayoutDescriptor::new(
        "nlst_trace_layout",
        &BindGroupLayoutEntries::sequential(
            compute,
            (
                uniform_buffer_sized(true, NonZeroU64::new(TRACE_PARAMS_BYTES)),
                storage_buffer_sized(false, None),
                storage_buffer_sized(false, None),
                storage_buffer_sized(false, None),
                storage_buffer_read_only_sized(false, None),
            ),
        ),
    );
    let rects_layout = BindGroupLayoutDescriptor::new(
        "nlst_rects_layout",
        &BindGroupLayoutEntries::sequential(
            compute,
            (
                storage_buffer_read_only_sized(false, None),
                storage_buffer_read_only_sized(false, None),
                storage_buffer_sized(false, None),
                storage_buffer_sized(false, None),
                uniform_buffer_sized(false, None),
            ),
        ),
    );
    let composite_layout = BindGroupLayoutDescriptor::new(
        "nlst_composite_layout",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::FRAGMENT,
            (
                uniform_buffer_sized(false, None),
                storage_buffer_read_only_sized(false, None),
                storage_buffer_read_only_sized(false, None),
                storage_buffer_read_only_sized(false, None),
                storage_buffer_read_only_sized(false, None),
            ),
        ),
    );
    let queue =
        |label: &'static str, layout: Vec<BindGroupLayoutDescriptor>, shader: &Handle<Shader>, entry: &'static str| {
            pipeline_cache.queue_compute_pipeline(ComputePipelineDescriptor {
                label: Some(label.into()),
                layout,
                shader: shader.clone(),
                entry_point: Some(entry.into()),
                ..default()
            })
        };
    let deform_vertices =
        queue("nlst_deform_vertices", vec![object_layout.clone()], &shaders.hull_update, "deform_vertices");
    let refit_nodes = queue("nlst_refit_nodes", vec![object_layout.clone()], &shaders.hull_update, "refit_nodes");
    let rects = queue("nlst_rects", vec![rects_layout.clone()], &shaders.rects, "object_rects");
    commands.insert_resource(NlstPipelines {
        object_layout,
        trace_layout,
        rects_layout,
        composite_layout,
        traces: HashMap::new(),
        trace_shader: shaders.trace.clone(),
        baseline_trace: None,
        deform_vertices,
        refit_nodes,
        rects,
        baseline_shader: shaders.baseline_trace.clone(),
        composite_shader: shaders.composite.clone(),
    });
}

impl SpecializedRenderPipeline for NlstPipelines {
    type Key = CompositeKey;

    fn specialize(&self, key: CompositeKey) -> RenderPipelineDescriptor {
        RenderPipelineDescriptor {
            label: Some("nlst_composite".into()),
            layout: vec![self.composite_layout.clone()],
            vertex: VertexState {
                shader: self.composite_shader.clone(),
                entry_point: Some("composite_vertex".into()),
                ..default()
            },
            fragment: Some(FragmentState {
                shader: self.composite_shader.clone(),
                entry_point: Some("composite_fragment".into()),
                targets: vec![Some(ColorTargetState { format: key.format, blend: None, write_mask: ColorWrites::ALL })],
                ..default()
            }),
            // Reverse-Z: nearer is greater. Meshes and SDF objects occlude each other both ways.
            depth_stencil: Some(DepthStencilState {
                format: TextureFormat::Depth32Float,
                depth_write_enabled: Some(true),
                depth_compare: Some(if key.depth_test {
                    CompareFunction::GreaterEqual
                } else {
                    CompareFunction::Always
                }),
                stencil: default(),
                bias: default(),
            }),
            multisample: MultisampleState { count: key.samples, ..default() },
            ..default()
        }
    }
}

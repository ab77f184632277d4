//! Bind group layouts and pipelines: the GPU hull update (deform, refit), the
//! screen rectangles, the trace (compute), the composite (fullscreen,
//! specialised on the view's format and sample count) and the shadow depth.

use bevy::platform::collections::HashMap;
use std::num::NonZeroU64;

use bevy::core_pipeline::prepass::{MOTION_VECTOR_PREPASS_FORMAT, NORMAL_PREPASS_FORMAT};
use bevy::pbr::{
    DfgLut, MeshPipeline, MeshPipelineKey, MeshPipelineViewLayoutKey, TONEMAPPING_LUT_SAMPLER_BINDING_INDEX,
    TONEMAPPING_LUT_TEXTURE_BINDING_INDEX,
};
use bevy::prelude::*;
use bevy::render::render_resource::binding_types::{
    storage_buffer_read_only_sized, storage_buffer_sized, uniform_buffer_sized,
};
use bevy::render::render_resource::*;
use nlst::gpu::TRACE_PARAMS_BYTES;

use bevy::shader::ShaderDefVal;

use super::NlstShaders;

/// Fields as in `CompositeUniform` of `composite.wgsl`: the view's rays as
/// the trace formed them, and its frame stamp.
#[derive(ShaderType, Clone, Debug, Default)]
pub(crate) struct CompositeUniform {
    pub clip_from_world: Mat4,
    pub view_from_clip: Mat4,
    pub eye: Vec3,
    pub orthographic: u32,
    pub forward: Vec3,
    pub max_steps: f32,
    pub right: Vec3,
    pub flags: u32,
    pub up: Vec3,
    pub stamp: u32,
    pub size: UVec2,
    pub origin: UVec2,
    pub samples: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}

/// Fields as in `PrepassMotion` of `composite_prepass.wgsl`: this frame's and
/// the previous frame's unjittered projections.
#[derive(ShaderType, Clone, Debug, Default)]
pub(crate) struct PrepassMotion {
    pub unjittered_clip_from_world: Mat4,
    pub previous_clip_from_world: Mat4,
}

/// Fields as in `ShadowDepthUniform` of `shadow_depth.wgsl`: a shadow view's
/// rays as its trace formed them, and its frame stamp.
#[derive(ShaderType, Clone, Debug, Default)]
pub(crate) struct ShadowDepthUniform {
    pub clip_from_world: Mat4,
    pub view_from_clip: Mat4,
    pub eye: Vec3,
    pub orthographic: u32,
    pub forward: Vec3,
    pub stamp: u32,
    pub right: Vec3,
    pub _pad0: u32,
    pub up: Vec3,
    pub _pad1: u32,
    pub size: UVec2,
    pub _pad2: UVec2,
}

/// Bytes of the shadow depth uniform, for the layout test against the WGSL.
pub fn shadow_depth_uniform_size() -> u64 {
    ShadowDepthUniform::min_size().get()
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
    /// Group 3 of the composite's prepass: the view's projections, each
    /// entry's motion and the deformed hits' previous points
    /// (`composite_prepass.wgsl`).
    pub motion_layout: BindGroupLayoutDescriptor,
    /// Group 0 of the deformation's motion: an object's bindings with its
    /// stack's previous floats at binding 4 (`deformation_motion.wgsl`).
    pub deformation_motion_object_layout: BindGroupLayoutDescriptor,
    /// Where each deformed hit's rest point was a frame ago, queued when a
    /// view first has motion vectors.
    deformation_motion: Option<CachedComputePipelineId>,
    deformation_motion_shader: Handle<Shader>,
    /// Group 0 of the per-object figures: the view's counters (`object_stats.wgsl`).
    pub object_stats_layout: BindGroupLayoutDescriptor,
    /// Counting what each object's pixels cost, queued when some view first
    /// asks for the figures.
    object_stats: Option<CachedComputePipelineId>,
    object_stats_shader: Handle<Shader>,
    /// A shadow view's uniform and its traced pixels (`shadow_depth.wgsl`).
    pub shadow_depth_layout: BindGroupLayoutDescriptor,
    /// Traced depth into a shadow map (depth only, no colour).
    pub shadow_depth: CachedRenderPipelineId,
    /// The NLST tracer per set of deformer kinds (bits `1 << kind`): each
    /// pipeline leaves out the kinds its objects lack. Queued on first use.
    pub traces: HashMap<u32, Tracer>,
    /// By deformer kinds and the hash of program and layers, their key and tracer: `None`
    /// where no shader could be generated.
    #[allow(clippy::type_complexity)]
    specialised: HashMap<(u32, u64), (Vec<u32>, Option<Tracer>)>,
    /// By a deformed tracer's `trace_main`: how to queue its `trace_decided`,
    /// and the id once queued ([`Self::with_decided`]).
    decided_recipes: HashMap<CachedComputePipelineId, ComputePipelineDescriptor>,
    decided: HashMap<CachedComputePipelineId, CachedComputePipelineId>,
    /// Generated shaders so far (their asset ids are numbered from it).
    specialised_shaders: u128,
    /// Traces given their specialised tracer since the count was last taken.
    pub specialised_in_use: usize,
    trace_shader: Handle<Shader>,
    /// The inverse-mapping baselines' tracer, queued when first used (it is
    /// only for comparisons, and lavapipe takes minutes to compile a tracer).
    pub baseline_trace: Option<CachedComputePipelineId>,
    pub deform_vertices: CachedComputePipelineId,
    /// As `deform_vertices`, the layer floats read from the layer uniform.
    pub deform_vertices_uniform: CachedComputePipelineId,
    pub refit_chunks: CachedComputePipelineId,
    pub refit_nodes: CachedComputePipelineId,
    pub rects: CachedComputePipelineId,
    baseline_shader: Handle<Shader>,
    composite_shader: Handle<Shader>,
    /// Bevy's mesh pipeline: the views' bind group layouts the composite lights with.
    mesh_pipeline: MeshPipeline,
    /// Bevy's DFG lookup texture is in the view bindings (its `dfg_lut` feature).
    dfg_lut: bool,
    /// The hull raster for NLST's start points.
    pub raster: super::hull_raster::HullRasterPipelines,
}

impl NlstPipelines {
    /// The tracing pipelines for a [`nlst::gpu::trace_method`] value and an
    /// object's deformer kinds, queued on first use. With `program` (the
    /// object's SDF program, and how many programs may be specialised), the
    /// tracer generated for that program once it has compiled, the generic
    /// one until then (or where it fails, or the limit is reached).
    pub fn trace_for(
        &mut self,
        method: u32,
        kinds: u32,
        program: Option<(&SpecialisedProgram, usize)>,
        pipeline_cache: &mut PipelineCache,
    ) -> Tracer {
        use nlst::gpu::trace_method::{INVERSE, REDUCED};
        if method != INVERSE && method != REDUCED {
            let generic = match self.traces.get(&kinds) {
                Some(id) => *id,
                None => {
                    let id = self.queue_trace(kinds, self.trace_shader.clone(), "generic", false, pipeline_cache);
                    *self.traces.entry(kinds).or_insert(id)
                }
            };
            let Some((program, limit)) = program else { return generic };
            let known = self.specialised.get(&(kinds, program.hash)).filter(|(key, _)| *key == program.key);
            let specialised = match known {
                Some((_, id)) => *id,
                None if self.specialised.len() >= limit => {
                    // Pipelines are never freed: a program that changes every
                    // frame must not queue a compilation every frame.
                    warn_once!(
                        "bevy_nlst: {limit} SDF programs specialised (NlstSettings::max_specialised_programs); \
                         the others are traced by the interpreter"
                    );
                    None
                }
                None => {
                    let id = self.queue_specialised(kinds, program, pipeline_cache);
                    self.specialised.insert((kinds, program.hash), (program.key.clone(), id));
                    id
                }
            };
            return match specialised {
                Some(tracer) if pipeline_cache.get_compute_pipeline(tracer.main).is_some() => {
                    self.specialised_in_use += 1;
                    tracer
                }
                _ => generic,
            };
        }
        let layout = self.trace_layouts();
        let main = *self.baseline_trace.get_or_insert_with(|| {
            pipeline_cache.queue_compute_pipeline(ComputePipelineDescriptor {
                label: Some("nlst_baseline_trace".into()),
                layout,
                shader: self.baseline_shader.clone(),
                entry_point: Some("trace_main".into()),
                ..default()
            })
        });
        Tracer { main, decided: None }
    }

    /// Every tracer's bind groups: the object, the view, the rasterised starts.
    fn trace_layouts(&self) -> Vec<BindGroupLayoutDescriptor> {
        vec![self.object_layout.clone(), self.trace_layout.clone(), self.raster.starts_layout.clone()]
    }

    /// Queues the NLST tracer of `shader` for objects with deformer `kinds`;
    /// for deformed objects keeps how to queue its entry point without the
    /// hull walk, which [`Self::with_decided`] queues once an object of it is
    /// rasterised (most never are: small on screen, or orthographic views).
    /// `specialised`: a generated shader ([`crate::shaders::specialised_trace_shader_defs`]).
    fn queue_trace(
        &mut self,
        kinds: u32,
        shader: Handle<Shader>,
        label: &str,
        specialised: bool,
        pipeline_cache: &PipelineCache,
    ) -> Tracer {
        let defs = if specialised {
            crate::shaders::specialised_trace_shader_defs(kinds)
        } else {
            crate::shaders::trace_shader_defs(kinds)
        };
        let shader_defs: Vec<ShaderDefVal> = defs.into_iter().map(ShaderDefVal::from).collect();
        let descriptor = |entry: &'static str| ComputePipelineDescriptor {
            label: Some(format!("nlst_{entry}_{label}_{kinds:02x}").into()),
            layout: self.trace_layouts(),
            shader: shader.clone(),
            shader_defs: shader_defs.clone(),
            entry_point: Some(entry.into()),
            ..default()
        };
        let main = pipeline_cache.queue_compute_pipeline(descriptor("trace_main"));
        if kinds & !nlst::gpu::LAYERS_IN_UNIFORM_BIT != 0 {
            self.decided_recipes.insert(main, descriptor("trace_decided"));
        }
        Tracer { main, decided: None }
    }

    /// The deformation's motion pipeline, queued on first use (views with
    /// motion vectors only); `None` until it has compiled.
    pub fn deformation_motion<'a>(&mut self, pipeline_cache: &'a PipelineCache) -> Option<&'a ComputePipeline> {
        let layout = vec![self.deformation_motion_object_layout.clone(), self.trace_layout.clone()];
        let shader = self.deformation_motion_shader.clone();
        queued_once(&mut self.deformation_motion, pipeline_cache, || ComputePipelineDescriptor {
            label: Some("nlst_deformation_motion".into()),
            layout,
            shader,
            shader_defs: vec![crate::shaders::LAYERS_PREVIOUS_DEF.into()],
            entry_point: Some("previous_points".into()),
            ..default()
        })
    }

    /// The per-object figures' pipeline, queued on first use; `None` until
    /// it has compiled.
    pub fn object_stats<'a>(&mut self, pipeline_cache: &'a PipelineCache) -> Option<&'a ComputePipeline> {
        let layout = vec![self.object_stats_layout.clone(), self.trace_layout.clone()];
        let shader = self.object_stats_shader.clone();
        queued_once(&mut self.object_stats, pipeline_cache, || ComputePipelineDescriptor {
            label: Some("nlst_object_stats".into()),
            layout,
            shader,
            entry_point: Some("count_object_pixels".into()),
            ..default()
        })
    }

    /// The per-object figures' pipeline once queued.
    pub fn object_stats_id(&self) -> Option<CachedComputePipelineId> {
        self.object_stats
    }

    /// The deformation's motion pipeline once queued.
    pub fn deformation_motion_id(&self) -> Option<CachedComputePipelineId> {
        self.deformation_motion
    }

    /// `tracer` with its entry point for the rays the raster decides whole,
    /// queued on first use; unchanged for an undeformed object's tracer (it
    /// has none).
    pub fn with_decided(&mut self, tracer: Tracer, pipeline_cache: &PipelineCache) -> Tracer {
        let Some(recipe) = self.decided_recipes.get(&tracer.main) else { return tracer };
        let id =
            *self.decided.entry(tracer.main).or_insert_with(|| pipeline_cache.queue_compute_pipeline(recipe.clone()));
        Tracer { decided: Some(id), ..tracer }
    }

    /// Hands the tracer of `program` to the pipeline cache and queues it;
    /// `None` where no module could be generated for it.
    fn queue_specialised(
        &mut self,
        kinds: u32,
        program: &SpecialisedProgram,
        pipeline_cache: &mut PipelineCache,
    ) -> Option<Tracer> {
        let (Some(module), Some(stack)) = (program.module.as_deref(), program.stack.as_deref()) else {
            warn_once!("bevy_nlst: an SDF program could not be specialised; it is traced by the interpreter");
            return None;
        };
        self.specialised_shaders += 1;
        let n = self.specialised_shaders;
        let handle = Handle::<Shader>::from(bevy::asset::uuid::Uuid::from_u128(SPECIALISED_SHADER_IDS + n));
        let source = crate::shaders::specialised_trace_shader_from(module, Some(stack));
        let path = format!("bevy_nlst/trace_specialised_{n}.wgsl");
        pipeline_cache.set_shader(handle.id(), super::checked_wgsl(source, path));
        Some(self.queue_trace(kinds, handle, &format!("program{n}"), true, pipeline_cache))
    }
}

/// An object's tracing pipelines, two entry points of one shader:
/// `trace_main` (any ray, with the hull walk) and, for deformed objects
/// whose start points are rasterised, `trace_decided` (the rays whose one
/// segment the rasterised hull decides, without the walk: nlst.wgsl,
/// docs/design.md "Where lavapipe spends its time"), `None` until queued by
/// [`NlstPipelines::with_decided`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Tracer {
    pub main: CachedComputePipelineId,
    pub decided: Option<CachedComputePipelineId>,
}

/// What an object's specialised tracer is generated from: its SDF program
/// and its deformer layers' structure in order (made when the object is
/// uploaded, so a frame only looks its tracer up).
pub(crate) struct SpecialisedProgram {
    /// Instruction words, the constants' bits, then the layers' structure
    /// ([`nlst::gpu::LayerStructure`]): equal for objects that can share a tracer.
    key: Vec<u32>,
    /// The hash of `key`.
    hash: u64,
    /// The generated program module; `None` where the program is invalid.
    module: Option<String>,
    /// The generated stack module; `None` where a layer kind is unknown.
    stack: Option<String>,
}

impl SpecialisedProgram {
    pub fn of(object: &nlst::gpu::GpuObject) -> Self {
        use std::hash::{BuildHasher, BuildHasherDefault, DefaultHasher};
        let (code, constants) = object.sdf_program();
        let layers = object.layer_structure();
        let key: Vec<u32> = code
            .iter()
            .copied()
            .chain(constants.iter().map(|c| c.to_bits()))
            .chain([u32::MAX])
            .chain(layers.iter().flat_map(|l| l.words()))
            .collect();
        let hash = BuildHasherDefault::<DefaultHasher>::default().hash_one(&key);
        SpecialisedProgram {
            key,
            hash,
            module: nlst::sdf::specialised_wgsl(code, constants),
            stack: nlst::gpu::specialised_stack_wgsl(&layers),
        }
    }
}

/// The asset ids of generated tracer shaders start here (a random base, so
/// they meet no other asset's).
const SPECIALISED_SHADER_IDS: u128 = 0x6e6c_7374_5f73_7065_6300_0000_0000_0000;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) struct CompositeKey {
    /// The view's key as Bevy's mesh pipelines take it (`ViewKeyCache`): the
    /// composite lights with the same view bindings and shader defs.
    pub view: MeshPipelineKey,
    pub format: TextureFormat,
    /// Off only for [`crate::settings::NlstDebugView::OnTop`].
    pub depth_test: bool,
    /// The prepass (depth, and normals and motion vectors where the view has
    /// those prepasses) rather than the main pass's colour and depth.
    pub prepass: bool,
}

/// The shader defs with which Bevy's mesh pipeline lights a view of `key`:
/// the view's features (tonemapping in LDR views, SSAO, environment maps,
/// prepasses, fog, the shadow filter) and what the renderer and Bevy's
/// features make available (read off its view layout and resources, since
/// Bevy's Cargo features are not ours to see).
fn pbr_view_shader_defs(key: MeshPipelineKey, mesh: &MeshPipeline, dfg_lut: bool) -> Vec<ShaderDefVal> {
    let mut defs: Vec<ShaderDefVal> = Vec::new();
    if key.contains(MeshPipelineKey::TONEMAP_IN_SHADER) {
        defs.push("TONEMAP_IN_SHADER".into());
        defs.push(ShaderDefVal::UInt(
            "TONEMAPPING_LUT_TEXTURE_BINDING_INDEX".into(),
            TONEMAPPING_LUT_TEXTURE_BINDING_INDEX,
        ));
        defs.push(ShaderDefVal::UInt(
            "TONEMAPPING_LUT_SAMPLER_BINDING_INDEX".into(),
            TONEMAPPING_LUT_SAMPLER_BINDING_INDEX,
        ));
        let methods = [
            (MeshPipelineKey::TONEMAP_METHOD_NONE, "TONEMAP_METHOD_NONE"),
            (MeshPipelineKey::TONEMAP_METHOD_REINHARD, "TONEMAP_METHOD_REINHARD"),
            (MeshPipelineKey::TONEMAP_METHOD_REINHARD_LUMINANCE, "TONEMAP_METHOD_REINHARD_LUMINANCE"),
            (MeshPipelineKey::TONEMAP_METHOD_ACES_FITTED, "TONEMAP_METHOD_ACES_FITTED"),
            (MeshPipelineKey::TONEMAP_METHOD_AGX, "TONEMAP_METHOD_AGX"),
            (
                MeshPipelineKey::TONEMAP_METHOD_SOMEWHAT_BORING_DISPLAY_TRANSFORM,
                "TONEMAP_METHOD_SOMEWHAT_BORING_DISPLAY_TRANSFORM",
            ),
            (MeshPipelineKey::TONEMAP_METHOD_BLENDER_FILMIC, "TONEMAP_METHOD_BLENDER_FILMIC"),
            (MeshPipelineKey::TONEMAP_METHOD_TONY_MC_MAPFACE, "TONEMAP_METHOD_TONY_MC_MAPFACE"),
            (MeshPipelineKey::TONEMAP_METHOD_PBR_NEUTRAL, "TONEMAP_METHOD_PBR_NEUTRAL"),
        ];
        let method = key.intersection(MeshPipelineKey::TONEMAP_METHOD_RESERVED_BITS);
        defs.extend(methods.iter().filter(|(bits, _)| *bits == method).map(|(_, def)| (*def).into()));
        if key.contains(MeshPipelineKey::DEBAND_DITHER) {
            defs.push("DEBAND_DITHER".into());
        }
    }
    let features = [
        (MeshPipelineKey::SCREEN_SPACE_AMBIENT_OCCLUSION, "SCREEN_SPACE_AMBIENT_OCCLUSION"),
        (MeshPipelineKey::ENVIRONMENT_MAP, "ENVIRONMENT_MAP"),
        (MeshPipelineKey::NORMAL_PREPASS, "NORMAL_PREPASS"),
        (MeshPipelineKey::DEPTH_PREPASS, "DEPTH_PREPASS"),
        (MeshPipelineKey::MOTION_VECTOR_PREPASS, "MOTION_VECTOR_PREPASS"),
        (MeshPipelineKey::DEFERRED_PREPASS, "DEFERRED_PREPASS"),
        (MeshPipelineKey::SCREEN_SPACE_REFLECTIONS, "SCREEN_SPACE_REFLECTIONS"),
        (MeshPipelineKey::CONTACT_SHADOWS, "CONTACT_SHADOWS"),
        (MeshPipelineKey::DISTANCE_FOG, "DISTANCE_FOG"),
        (MeshPipelineKey::ATMOSPHERE, "ATMOSPHERE"),
    ];
    defs.extend(features.iter().filter(|(bit, _)| key.contains(*bit)).map(|(_, def)| (*def).into()));
    // Irradiance volumes need binding arrays of 3D textures (not on the web).
    let irradiance_volumes = cfg!(not(target_arch = "wasm32"));
    if irradiance_volumes {
        defs.push("IRRADIANCE_VOLUMES_ARE_USABLE".into());
        if key.contains(MeshPipelineKey::IRRADIANCE_VOLUME) {
            defs.push("IRRADIANCE_VOLUME".into());
        }
    }
    if key.msaa_samples() > 1 {
        defs.push("MULTISAMPLED".into());
    }
    let filter = key.intersection(MeshPipelineKey::SHADOW_FILTER_METHOD_RESERVED_BITS);
    let filters = [
        (MeshPipelineKey::SHADOW_FILTER_METHOD_HARDWARE_2X2, "SHADOW_FILTER_METHOD_HARDWARE_2X2"),
        (MeshPipelineKey::SHADOW_FILTER_METHOD_GAUSSIAN, "SHADOW_FILTER_METHOD_GAUSSIAN"),
        (MeshPipelineKey::SHADOW_FILTER_METHOD_TEMPORAL, "SHADOW_FILTER_METHOD_TEMPORAL"),
    ];
    defs.extend(filters.iter().filter(|(bits, _)| *bits == filter).map(|(_, def)| (*def).into()));
    if mesh.binding_arrays_are_usable {
        defs.push("MULTIPLE_LIGHT_PROBES_IN_ARRAY".into());
        defs.push("MULTIPLE_LIGHTMAPS_IN_ARRAY".into());
    }
    if mesh.clustered_decals_are_usable {
        defs.push("CLUSTERED_DECALS_ARE_USABLE".into());
    }
    // Bevy's optional lookup textures, where its features put them in the view bindings.
    let layout = MeshPipelineViewLayoutKey::from(key);
    if layout.contains(MeshPipelineViewLayoutKey::STBN) {
        defs.push("BLUE_NOISE_TEXTURE".into());
    }
    if layout.contains(MeshPipelineViewLayoutKey::AREA_LIGHT_LUTS) {
        defs.push("AREA_LIGHT_LUTS".into());
    }
    if dfg_lut {
        defs.push("DFG_LUT".into());
    }
    defs
}

pub(crate) fn init_pipelines(
    mut commands: Commands,
    shaders: Res<NlstShaders>,
    pipeline_cache: Res<PipelineCache>,
    mesh_pipeline: Res<MeshPipeline>,
    dfg_lut: Option<Res<DfgLut>>,
) {
    let compute = ShaderStages::COMPUTE;
    // Per object: words, floats, layout, the deformed hull the GPU writes, and
    // the layer uniform (read by the pipelines of shader def NLST_LAYERS_UNIFORM).
    // Binding 4 as the shaders that read the layer floats there declare it.
    let object_layout_with = |label: &'static str, layers: BindGroupLayoutEntryBuilder| {
        BindGroupLayoutDescriptor::new(
            label,
            &BindGroupLayoutEntries::sequential(
                compute,
                (
                    storage_buffer_read_only_sized(false, None),
                    storage_buffer_read_only_sized(false, None),
                    // At a dynamic offset: the program arena holds many
                    // shapes' layouts (program_arena.rs); 0 for an object's own.
                    uniform_buffer_sized(true, None),
                    storage_buffer_sized(false, None),
                    layers,
                ),
            ),
        )
    };
    let object_layout = object_layout_with("nlst_object_layout", uniform_buffer_sized(false, None));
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
                // The hits' rest points (deformed objects in views with motion vectors).
                storage_buffer_sized(false, None),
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
    // Group 2 of the composite (0 and 1 are Bevy's mesh view bindings): the
    // view's rays and stamp, its traced pixels and materials.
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
    let motion_layout = BindGroupLayoutDescriptor::new(
        "nlst_motion_layout",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::FRAGMENT,
            (
                uniform_buffer_sized(false, None),
                storage_buffer_read_only_sized(false, None),
                storage_buffer_read_only_sized(false, None),
            ),
        ),
    );
    // The same with the stack's previous floats at binding 4 (NLST_LAYERS_PREVIOUS).
    let deformation_motion_object_layout =
        object_layout_with("nlst_deformation_motion_object_layout", storage_buffer_read_only_sized(false, None));
    let shadow_depth_layout = BindGroupLayoutDescriptor::new(
        "nlst_shadow_depth_layout",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::FRAGMENT,
            (
                uniform_buffer_sized(false, None),
                storage_buffer_read_only_sized(false, None),
                storage_buffer_read_only_sized(false, None),
                storage_buffer_read_only_sized(false, None),
            ),
        ),
    );
    let shadow_depth = pipeline_cache.queue_render_pipeline(RenderPipelineDescriptor {
        label: Some("nlst_shadow_depth".into()),
        layout: vec![shadow_depth_layout.clone()],
        vertex: VertexState {
            shader: shaders.shadow_depth.clone(),
            entry_point: Some("shadow_depth_vertex".into()),
            ..default()
        },
        fragment: Some(FragmentState {
            shader: shaders.shadow_depth.clone(),
            entry_point: Some("shadow_depth_fragment".into()),
            targets: vec![],
            ..default()
        }),
        // Bevy's shadow maps: reverse Z, nearer is greater, no bias (receivers apply it).
        depth_stencil: Some(DepthStencilState {
            format: bevy::core_pipeline::core_3d::CORE_3D_DEPTH_FORMAT,
            depth_write_enabled: Some(true),
            depth_compare: Some(CompareFunction::GreaterEqual),
            stencil: default(),
            bias: default(),
        }),
        ..default()
    });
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
    let deform_vertices_uniform = pipeline_cache.queue_compute_pipeline(ComputePipelineDescriptor {
        label: Some("nlst_deform_vertices_uniform".into()),
        layout: vec![object_layout.clone()],
        shader: shaders.hull_update.clone(),
        shader_defs: vec![crate::shaders::LAYERS_UNIFORM_DEF.into()],
        entry_point: Some("deform_vertices".into()),
        ..default()
    });
    let refit_chunks = queue("nlst_refit_chunks", vec![object_layout.clone()], &shaders.hull_update, "refit_chunks");
    let refit_nodes = queue("nlst_refit_nodes", vec![object_layout.clone()], &shaders.hull_update, "refit_nodes");
    let rects = queue("nlst_rects", vec![rects_layout.clone()], &shaders.rects, "object_rects");
    let trace_layout_for_raster = trace_layout.clone();
    commands.insert_resource(NlstPipelines {
        object_layout,
        trace_layout,
        rects_layout,
        composite_layout,
        motion_layout,
        deformation_motion_object_layout,
        deformation_motion: None,
        deformation_motion_shader: shaders.deformation_motion.clone(),
        object_stats_layout: BindGroupLayoutDescriptor::new(
            "nlst_object_stats_layout",
            &BindGroupLayoutEntries::single(ShaderStages::COMPUTE, storage_buffer_sized(false, None)),
        ),
        object_stats: None,
        object_stats_shader: shaders.object_stats.clone(),
        shadow_depth_layout,
        shadow_depth,
        traces: HashMap::default(),
        specialised: HashMap::default(),
        decided_recipes: HashMap::default(),
        decided: HashMap::default(),
        specialised_shaders: 0,
        specialised_in_use: 0,
        trace_shader: shaders.trace.clone(),
        baseline_trace: None,
        deform_vertices,
        deform_vertices_uniform,
        refit_chunks,
        refit_nodes,
        rects,
        baseline_shader: shaders.baseline_trace.clone(),
        composite_shader: shaders.composite.clone(),
        mesh_pipeline: mesh_pipeline.clone(),
        // Bevy's DFG lookup texture is a real image only with its `dfg_lut` feature.
        dfg_lut: dfg_lut.is_some_and(|lut| lut.texture != Handle::default()),
        raster: super::hull_raster::HullRasterPipelines::queue(
            &shaders.hull_raster,
            &shaders.raster_list,
            &trace_layout_for_raster,
            &pipeline_cache,
        ),
    });
}

impl SpecializedRenderPipeline for NlstPipelines {
    type Key = CompositeKey;

    fn specialize(&self, key: CompositeKey) -> RenderPipelineDescriptor {
        let view_layout = self.mesh_pipeline.get_view_layout(key.view.into());
        let shader_defs = pbr_view_shader_defs(key.view, &self.mesh_pipeline, self.dfg_lut);
        let mut layout = vec![view_layout.main_layout, view_layout.binding_array_layout, self.composite_layout.clone()];
        let (label, entry_point, targets) = if key.prepass {
            // The view bindings hold the prepass textures it writes: none of them.
            layout = vec![view_layout.empty_layout.clone(), view_layout.empty_layout, self.composite_layout.clone()];
            layout.push(self.motion_layout.clone());
            // Bevy's prepass attachments: normals at 0, motion vectors at 1.
            let target =
                |on: bool, format| on.then_some(ColorTargetState { format, blend: None, write_mask: ColorWrites::ALL });
            let mut targets = vec![
                target(key.view.contains(MeshPipelineKey::NORMAL_PREPASS), NORMAL_PREPASS_FORMAT),
                target(key.view.contains(MeshPipelineKey::MOTION_VECTOR_PREPASS), MOTION_VECTOR_PREPASS_FORMAT),
            ];
            while targets.last().is_some_and(Option::is_none) {
                targets.pop();
            }
            ("nlst_composite_prepass", "composite_prepass_fragment", targets)
        } else {
            let target = ColorTargetState { format: key.format, blend: None, write_mask: ColorWrites::ALL };
            ("nlst_composite", "composite_fragment", vec![Some(target)])
        };
        RenderPipelineDescriptor {
            label: Some(label.into()),
            layout,
            vertex: VertexState {
                shader: self.composite_shader.clone(),
                entry_point: Some("composite_vertex".into()),
                shader_defs: shader_defs.clone(),
                ..default()
            },
            fragment: Some(FragmentState {
                shader: self.composite_shader.clone(),
                entry_point: Some(entry_point.into()),
                shader_defs,
                targets,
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
            multisample: MultisampleState { count: key.view.msaa_samples(), ..default() },
            ..default()
        }
    }
}

/// The pipeline `slot` holds, queued from `descriptor` on first use; `None`
/// until it has compiled.
fn queued_once<'a>(
    slot: &mut Option<CachedComputePipelineId>,
    pipeline_cache: &'a PipelineCache,
    descriptor: impl FnOnce() -> ComputePipelineDescriptor,
) -> Option<&'a ComputePipeline> {
    let id = *slot.get_or_insert_with(|| pipeline_cache.queue_compute_pipeline(descriptor()));
    pipeline_cache.get_compute_pipeline(id)
}

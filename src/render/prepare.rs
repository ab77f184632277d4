//! GPU buffers. Per object: created when its hull's triangles change, the
//! deformer parameters rewritten in place when they change, and then the hull
//! re-deformed on the GPU (`hull_update.wgsl`). Per view: one buffer of every
//! object's trace parameters (written once a frame), the screen rectangles and
//! indirect dispatches the GPU fills in, and the shared per-pixel outputs;
//! the same for each of Bevy's shadow views, whose per-pixel outputs are one
//! set for all of them.

use std::collections::{HashMap, HashSet};
use std::num::NonZeroU64;
use std::sync::{Arc, Weak};

use bevy::camera::visibility::RenderLayers;
use bevy::core_pipeline::prepass::{MotionVectorPrepass, PreviousViewData};
use bevy::ecs::entity::{EntityHashMap, EntityHashSet};
use bevy::math::Affine3A;
use bevy::math::primitives::ViewFrustum;
use bevy::pbr::{MeshPipelineKey, ShadowView, ViewKeyCache};
use bevy::prelude::*;
use bevy::render::camera::{ExtractedCamera, TemporalJitter};
use bevy::render::render_resource::*;
use bevy::render::renderer::{RenderDevice, RenderQueue};
use bevy::render::view::{ExtractedView, ViewTarget};
use nlst::gpu::{
    GpuObject, GpuStack, GpuTraceParams, TRACE_PARAMS_BYTES, f32_bytes, gpu_gradient_step, trace_method, u32_bytes,
};

use super::extract::ExtractedSdfObjects;
use super::hull_raster::{RasterDraw, RasterTargets, RasterView};
use super::kept_bind_group::{Bound, KeptBindGroup};
use super::pipelines::{
    CompositeKey, CompositeUniform, NlstPipelines, PrepassMotion, ShadowDepthUniform, SpecialisedProgram, Tracer,
};
use super::program_arena::ProgramArena;
use super::timing::RenderCpuTime;
use super::uploads::{FrameUploads, StagedUniform};
use crate::settings::NlstDebugView;

/// Bytes of one object's deformed bounds in [`ObjectBounds`]: min and max as `vec4`s.
const BOUNDS_BYTES: u64 = 32;

/// Bytes of one entry's `ObjectMotion` (`composite_prepass.wgsl`): two
/// `mat4x4<f32>` and a `vec4<u32>`.
const OBJECT_MOTION_BYTES: u64 = 144;

/// An object's buffers and bind groups on the GPU: its own, or shared by
/// the objects without layers that draw one shape ([`GpuObjectCache`]).
#[derive(Clone)]
struct ObjectBuffers {
    floats: Buffer,
    /// Its stack's floats where the tracer reads them from a uniform buffer
    /// ([`nlst::gpu::GpuObject::layers_in_uniform`]), else a stub.
    layer_uniform: Buffer,
    deformed: Buffer,
    bind_group: BindGroup,
    /// Its hull's triangles for the start-point raster.
    raster: RasterDraw,
    /// Bytes of its buffers (words, floats, layout, deformed, layer uniform).
    bytes: u64,
}

pub(crate) struct CachedObject {
    /// The main world's encoding these buffers hold.
    encoding: Weak<GpuObject>,
    generation: u64,
    stack_generation: u64,
    /// The `fixed_generation` of the stack whose fixed floats it holds.
    fixed_generation: u64,
    buffers: ObjectBuffers,
    /// Where the buffers are shared: the key of [`GpuObjectCache::shared`].
    shared: Option<usize>,
    layers_in_uniform: bool,
    /// Around its rest hull, object space: (centre, radius).
    rest_sphere: ([f32; 3], f32),
    /// Where its deformed bounds go in [`ObjectBounds`].
    pub bounds_slot: u32,
    /// The GPU hull update has yet to run for the current stack.
    stale: bool,
    /// The GPU hull update ran at least once: the bounds are valid.
    pub ready: bool,
    vertices: u32,
    nodes: u32,
    chunks: u32,
    /// Its tracer key: deformer kinds as bits `1 << kind`, and where its
    /// layer floats are (which trace pipeline it takes,
    /// [`nlst::gpu::GpuObject::tracer_key`]).
    kinds: u32,
    /// Its SDF program (which specialised tracer it takes).
    program: SpecialisedProgram,
    /// Where its shape is in [`GpuObjectCache::arena`]: the dynamic offset
    /// of its layout there (objects without layers).
    arena_offset: Option<u32>,
    /// Objects with deformer layers: its stack a frame ago, for the
    /// deformation's own motion vectors.
    previous: Option<PreviousStack>,
}

/// A deformer stack's floats of the previous frame, on the GPU, where the
/// deformation's motion pass (`deformation_motion.wgsl`) reads them: written
/// only while some camera has a motion-vector prepass (docs/design.md,
/// "Prepasses").
struct PreviousStack {
    buffer: Buffer,
    /// The object's bindings with `buffer` at binding 4.
    bind_group: BindGroup,
    /// This frame's stack (as extracted): the next frame's previous one.
    current: Option<Arc<GpuStack>>,
    /// `buffer` holds the previous frame's floats (false until a frame with
    /// motion vectors has seen the object).
    valid: bool,
    /// `buffer` differs from `current`: written again next frame even if the
    /// stack stays still, or its motion would never end.
    differs: bool,
    /// The `fixed_generation` of `current`.
    current_fixed: u64,
    /// The `fixed_generation` of the stack whose fixed floats (its weight
    /// volumes) `buffer` holds, if any: while it is that of the stack
    /// written, only the posed floats are written.
    held_fixed: Option<u64>,
}

impl PreviousStack {
    /// Forgets the stacks seen: the next frame starts without motion of its
    /// own, as a new object's does.
    fn restart(&mut self) {
        self.current = None;
        self.valid = false;
    }

    fn new(buffer: Buffer, bind_group: BindGroup) -> Self {
        PreviousStack {
            buffer,
            bind_group,
            current: None,
            valid: false,
            differs: false,
            current_fixed: 0,
            held_fixed: None,
        }
    }

    /// Advances a frame: `stack` is this frame's, of `fixed_generation`;
    /// `changed` whether it changed since the last one; `tracked` whether any
    /// view wants it.
    fn advance(
        &mut self,
        device: &RenderDevice,
        uploads: &mut FrameUploads,
        stack: &Arc<GpuStack>,
        fixed_generation: u64,
        changed: bool,
        tracked: bool,
    ) {
        let before_fixed = std::mem::replace(&mut self.current_fixed, fixed_generation);
        let before = self.current.replace(stack.clone()).filter(|c| c.floats.len() == stack.floats.len());
        if !tracked {
            self.valid = false;
            return;
        }
        match before {
            Some(before) if self.valid => {
                if changed || self.differs {
                    self.hold(device, uploads, &before, before_fixed);
                }
                self.differs = changed;
            }
            // First frame seen (or a new layout): no motion of its own yet.
            _ => {
                self.hold(device, uploads, stack, fixed_generation);
                self.valid = true;
                self.differs = false;
            }
        }
    }

    /// Writes `stack` (of `fixed_generation`) into `buffer`: its posed floats
    /// alone where `buffer` holds its weight volumes already.
    fn hold(&mut self, device: &RenderDevice, uploads: &mut FrameUploads, stack: &GpuStack, fixed_generation: u64) {
        let posed_only = self.held_fixed == Some(fixed_generation);
        write_stack_floats(device, uploads, &self.buffer, 0, stack, posed_only);
        self.held_fixed = Some(fixed_generation);
    }
}

/// Writes `stack`'s floats into `target` from byte `base`: only its posed
/// floats ([`GpuStack::posed_spans`]) where `posed_only` (the target holds
/// the same weight volumes already), else all of them.
fn write_stack_floats(
    device: &RenderDevice,
    uploads: &mut FrameUploads,
    target: &Buffer,
    base: u64,
    stack: &GpuStack,
    posed_only: bool,
) {
    let spans = if posed_only { stack.posed_spans() } else { vec![(0, stack.floats.len() as u32)] };
    for (start, end) in spans {
        let floats = &stack.floats[start as usize..end as usize];
        uploads.write_floats(device, target, base + 4 * start as u64, floats);
    }
}

impl CachedObject {
    /// Writes `o`'s stack, a new pose of the layers these buffers hold,
    /// where the shaders read it (the same weight volumes are not written
    /// again), for the GPU to re-deform the hull.
    fn write_pose(&mut self, device: &RenderDevice, uploads: &mut FrameUploads, o: &super::extract::ExtractedObject) {
        let (target, base) = if self.layers_in_uniform {
            (&self.buffers.layer_uniform, 0)
        } else {
            (&self.buffers.floats, 4 * o.gpu.layout.deform_floats as u64)
        };
        write_stack_floats(device, uploads, target, base, &o.stack, self.fixed_generation == o.fixed_generation);
        self.stack_generation = o.stack_generation;
        self.fixed_generation = o.fixed_generation;
        self.stale = true;
    }
}

/// Buffers each object holds (words, floats, layout, deformed, layer uniform).
const OBJECT_BUFFERS: usize = 5;

/// Uploaded objects by main-world entity.
#[derive(Resource, Default)]
pub(crate) struct GpuObjectCache {
    pub objects: EntityHashMap<CachedObject>,
    /// Buffers an object's last encoding replaced while the main world still
    /// holds that encoding: a settled object's of the triangles it moved
    /// with, which its next move takes back (docs/design.md, "Settled
    /// objects") without uploading them again.
    parked: EntityHashMap<CachedObject>,
    /// The buffers of objects without layers, by their encoding (its
    /// address): every object that draws one shape without layers has the
    /// main world's one encoding of it (docs/design.md, "Shared hulls"),
    /// and so shares one upload, one bind group and one refit hull.
    shared: HashMap<usize, (Weak<GpuObject>, ObjectBuffers)>,
    /// Whether [`Self::shared`] may hold buffers no object uses any more:
    /// an object left the cache or took a new encoding.
    shared_stale: bool,
    /// Frames since [`Self::shared`] was last swept.
    unswept_frames: u32,
    /// The programs of [`Self::shared`]'s shapes, under one bind group.
    arena: ProgramArena,
    /// [`Self::shared`] gained or lost a shape since the arena was built.
    arena_stale: bool,
}

/// At most this many frames between sweeps of the shared buffers, for an
/// encoding whose last holder lets go of it later than its objects do.
const SHARED_SWEEP_FRAMES: u32 = 64;

/// Every object's deformed bounds (object space), by bounds slot: what the
/// screen rectangles are computed from, on the GPU.
#[derive(Resource, Default)]
pub(crate) struct ObjectBounds {
    pub buffer: Option<Buffer>,
    capacity: u32,
    free: Vec<u32>,
    next: u32,
}

impl ObjectBounds {
    fn allocate(&mut self) -> u32 {
        self.free.pop().unwrap_or_else(|| {
            self.next += 1;
            self.next - 1
        })
    }
}

/// Uploads an object's encoding: its buffers and bind groups, and its words
/// and layout buffers (which the deformation's motion pass binds too).
fn upload_object(
    device: &RenderDevice,
    pipelines: &NlstPipelines,
    pipeline_cache: &PipelineCache,
    o: &super::extract::ExtractedObject,
) -> (ObjectBuffers, Buffer, Buffer) {
    let buffer = |label: &str, contents: &[u8], usage| {
        device.create_buffer_with_data(&BufferInitDescriptor { label: Some(label), contents, usage })
    };
    let words = buffer("nlst_words", &u32_bytes(&o.gpu.words), BufferUsages::STORAGE);
    let gpu = o.gpu.with_stack(&o.stack);
    let floats = buffer("nlst_floats", &f32_bytes(&gpu.floats), BufferUsages::STORAGE | BufferUsages::COPY_DST);
    let layout = buffer("nlst_layout", &u32_bytes(&o.gpu.layout.to_words()), BufferUsages::UNIFORM);
    let layer_uniform =
        buffer("nlst_layer_uniform", &f32_bytes(&gpu.layer_uniform()), BufferUsages::UNIFORM | BufferUsages::COPY_DST);
    let deformed = device.create_buffer(&BufferDescriptor {
        label: Some("nlst_deformed"),
        size: 16 * o.gpu.deformed_len() as u64,
        usage: BufferUsages::STORAGE | BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let bind_group = device.create_bind_group(
        "nlst_object",
        &pipeline_cache.get_bind_group_layout(&pipelines.object_layout),
        &BindGroupEntries::sequential((
            words.as_entire_binding(),
            floats.as_entire_binding(),
            layout.as_entire_binding(),
            deformed.as_entire_binding(),
            layer_uniform.as_entire_binding(),
        )),
    );
    let raster = RasterDraw {
        object: device.create_bind_group(
            "nlst_raster_object",
            &pipeline_cache.get_bind_group_layout(&pipelines.raster.object_layout),
            &BindGroupEntries::sequential((
                words.as_entire_binding(),
                layout.as_entire_binding(),
                deformed.as_entire_binding(),
            )),
        ),
        triangles: o.gpu.layout.hull_triangle_count,
    };
    let bytes = words.size() + floats.size() + layout.size() + deformed.size() + layer_uniform.size();
    (ObjectBuffers { floats, layer_uniform, deformed, bind_group, raster, bytes }, words, layout)
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn prepare_objects(
    objects: Res<ExtractedSdfObjects>,
    motion_views: Query<(), (With<ExtractedCamera>, With<MotionVectorPrepass>)>,
    mut cache: ResMut<GpuObjectCache>,
    mut bounds: ResMut<ObjectBounds>,
    device: Res<RenderDevice>,
    mut uploads: ResMut<FrameUploads>,
    pipelines: Option<Res<NlstPipelines>>,
    pipeline_cache: Res<PipelineCache>,
    time: Res<RenderCpuTime>,
) {
    let _timed = time.scope();
    time.set_pipelines_compiling(pipeline_cache.waiting_pipelines().count());
    let Some(pipelines) = pipelines else { return };
    let live: EntityHashSet = objects.objects.iter().map(|o| o.entity).collect();
    let mut left = false;
    cache.objects.retain(|e, c| {
        let keep = live.contains(e);
        if !keep {
            bounds.free.push(c.bounds_slot);
            left = true;
        }
        keep
    });
    // A parked entry's bounds slot is its object's live one: not freed here.
    if !cache.parked.is_empty() {
        cache.parked.retain(|e, c| live.contains(e) && c.encoding.strong_count() > 0);
    }
    // Shared buffers whose encoding the main world dropped (every object
    // still using them holds them). Swept only when that may have happened:
    // each check follows an encoding's pointer, a cache miss a shape once
    // hundreds of shapes are drawn.
    cache.unswept_frames += 1;
    if left || std::mem::take(&mut cache.shared_stale) || cache.unswept_frames >= SHARED_SWEEP_FRAMES {
        let shapes = cache.shared.len();
        cache.shared.retain(|_, (gpu, _)| gpu.strong_count() > 0);
        cache.unswept_frames = 0;
        cache.arena_stale |= cache.shared.len() != shapes;
    }
    // The stacks' previous floats kept only while a view has motion vectors.
    let tracked = objects.settings.write_prepasses && !motion_views.is_empty();
    for o in &objects.objects {
        if let Some(c) = cache.objects.get_mut(&o.entity)
            && c.generation == o.generation
        {
            let changed = c.stack_generation != o.stack_generation;
            if let Some(previous) = &mut c.previous {
                previous.advance(&device, &mut uploads, &o.stack, o.fixed_generation, changed, tracked);
            }
            if changed {
                // A new pose: rewrite the parameters in place (where the
                // shaders read them), re-deform on the GPU. The same weight
                // volumes are not written again.
                c.write_pose(&device, &mut uploads, o);
            }
            continue;
        }
        // A settled object moving again, with the encoding it moved with:
        // its parked buffers, in the current pose.
        if let Some(mut c) =
            cache.parked.remove(&o.entity).filter(|c| c.encoding.upgrade().is_some_and(|gpu| Arc::ptr_eq(&gpu, &o.gpu)))
        {
            if let Some(replaced) = cache.objects.remove(&o.entity) {
                c.bounds_slot = replaced.bounds_slot;
            }
            c.generation = o.generation;
            c.write_pose(&device, &mut uploads, o);
            if let Some(previous) = &mut c.previous {
                previous.restart();
                previous.advance(&device, &mut uploads, &o.stack, o.fixed_generation, false, tracked);
            }
            cache.objects.insert(o.entity, c);
            continue;
        }
        // Without layers, the objects of one shape share its buffers.
        let key =
            (o.gpu.layout.deform_layer_count == 0 && o.stack.floats.is_empty()).then_some(Arc::as_ptr(&o.gpu) as usize);
        let shared = key
            .and_then(|k| cache.shared.get(&k))
            .filter(|(gpu, _)| gpu.upgrade().is_some_and(|gpu| Arc::ptr_eq(&gpu, &o.gpu)))
            .map(|(_, b)| b.clone());
        let (buffers, words, layout) = match shared {
            Some(b) => (b, None, None),
            None => {
                let (b, words, layout) = upload_object(&device, &pipelines, &pipeline_cache, o);
                if let Some(k) = key {
                    cache.shared.insert(k, (Arc::downgrade(&o.gpu), b.clone()));
                    cache.arena_stale = true;
                }
                (b, Some(words), Some(layout))
            }
        };
        let own = words.zip(layout).filter(|_| o.gpu.tracer_key() & !nlst::gpu::LAYERS_IN_UNIFORM_BIT != 0);
        let mut previous = own.map(|(words, layout)| {
            let buffer = new_buffer(
                &device,
                "nlst_previous_layers",
                4 * o.stack.floats.len() as u64,
                BufferUsages::STORAGE | BufferUsages::COPY_DST,
            );
            let bind_group = device.create_bind_group(
                "nlst_deformation_motion_object",
                &pipeline_cache.get_bind_group_layout(&pipelines.deformation_motion_object_layout),
                &BindGroupEntries::sequential((
                    words.as_entire_binding(),
                    buffers.floats.as_entire_binding(),
                    layout.as_entire_binding(),
                    buffers.deformed.as_entire_binding(),
                    buffer.as_entire_binding(),
                )),
            );
            PreviousStack::new(buffer, bind_group)
        });
        if let Some(previous) = &mut previous {
            previous.advance(&device, &mut uploads, &o.stack, o.fixed_generation, false, tracked);
        }
        cache.shared_stale = true;
        // A shape already in the arena (a new instance of it); a new shape
        // takes its offset when it joins the arena below.
        let arena_offset = key.and_then(|k| cache.arena.offset(k));
        let bounds_slot = match cache.objects.remove(&o.entity) {
            Some(old) => {
                let slot = old.bounds_slot;
                // Kept while the main world keeps its encoding (a settled
                // object's of the triangles it moved with).
                if old.shared.is_none() && old.encoding.strong_count() > 0 {
                    cache.parked.insert(o.entity, old);
                }
                slot
            }
            None => bounds.allocate(),
        };
        cache.objects.insert(
            o.entity,
            CachedObject {
                encoding: Arc::downgrade(&o.gpu),
                generation: o.generation,
                stack_generation: o.stack_generation,
                fixed_generation: o.fixed_generation,
                buffers,
                shared: key,
                layers_in_uniform: o.gpu.layers_in_uniform(),
                rest_sphere: o.gpu.rest_bounding_sphere(),
                bounds_slot,
                stale: true,
                ready: false,
                vertices: o.gpu.layout.hull_vertex_count,
                nodes: o.gpu.layout.bvh_node_count,
                chunks: o.gpu.refit_chunks(),
                kinds: o.gpu.tracer_key(),
                program: SpecialisedProgram::of(&o.gpu),
                arena_offset,
                previous,
            },
        );
    }
    if std::mem::take(&mut cache.arena_stale) {
        let cache = &mut *cache;
        let layout = pipeline_cache.get_bind_group_layout(&pipelines.object_layout);
        let shapes = cache.shared.iter().map(|(k, (gpu, b))| (*k, gpu, &b.deformed, &b.layer_uniform));
        // Slots move only where the arena's buffers were made anew; else
        // only the shapes that joined have offsets to take.
        let moved = cache.arena.sync(&device, &mut uploads, &layout, shapes);
        for c in cache.objects.values_mut().filter(|c| moved || (c.shared.is_some() && c.arena_offset.is_none())) {
            c.arena_offset = c.shared.and_then(|k| cache.arena.offset(k));
        }
    }
    // Room for every slot; a new buffer needs every object's bounds again.
    if bounds.buffer.is_none() || bounds.next > bounds.capacity {
        let capacity = bounds.next.next_power_of_two().max(64);
        bounds.buffer = Some(device.create_buffer(&BufferDescriptor {
            label: Some("nlst_object_bounds"),
            size: capacity as u64 * BOUNDS_BYTES,
            usage: BufferUsages::STORAGE | BufferUsages::COPY_DST,
            mapped_at_creation: false,
        }));
        bounds.capacity = capacity;
        for c in cache.objects.values_mut() {
            c.stale = true;
        }
    }
}

/// The GPU hull update of every object whose deformation changed: deform the
/// rest vertices, refit the BVH, copy the root box into [`ObjectBounds`].
/// Recorded after the new poses' uploads, in the frame's uploads'
/// submission, before the frame's passes.
pub(crate) fn update_hulls_on_gpu(
    mut cache: ResMut<GpuObjectCache>,
    bounds: Res<ObjectBounds>,
    device: Res<RenderDevice>,
    mut uploads: ResMut<FrameUploads>,
    pipelines: Option<Res<NlstPipelines>>,
    pipeline_cache: Res<PipelineCache>,
    time: Res<RenderCpuTime>,
) {
    let _timed = time.scope();
    let (Some(pipelines), Some(bounds_buffer)) = (pipelines, bounds.buffer.as_ref()) else { return };
    let (Some(deform), Some(deform_uniform), Some(chunks), Some(refit)) = (
        pipeline_cache.get_compute_pipeline(pipelines.deform_vertices),
        pipeline_cache.get_compute_pipeline(pipelines.deform_vertices_uniform),
        pipeline_cache.get_compute_pipeline(pipelines.refit_chunks),
        pipeline_cache.get_compute_pipeline(pipelines.refit_nodes),
    ) else {
        return;
    };
    let cache = &mut *cache;
    if !cache.objects.values().any(|c| c.stale) {
        // A new arena takes its shapes' boxes from their refit hulls.
        cache.arena.record_box_copies(uploads.encoder(&device), std::iter::empty());
        return;
    }
    // Shared buffers are deformed and refit once (for the first of their
    // stale objects); every object's bounds are copied to its own slot.
    let mut once = HashSet::new();
    let updated: Vec<&CachedObject> =
        cache.objects.values().filter(|c| c.stale && c.shared.is_none_or(|k| once.insert(k))).collect();
    let encoder = uploads.encoder(&device);
    // Deform the vertices, box the refit's chunks, then the nodes: one pass
    // each, so each reads what the one before wrote.
    // The vertices by the pipeline that reads the object's layer floats where
    // they are.
    type Invocations = fn(&CachedObject) -> u32;
    let steps: [(&str, [&ComputePipeline; 2], Invocations); 3] = [
        ("nlst_deform_vertices", [deform, deform_uniform], |c| c.vertices),
        ("nlst_refit_chunks", [chunks, chunks], |c| c.chunks),
        ("nlst_refit_nodes", [refit, refit], |c| c.nodes),
    ];
    for (label, pipeline, invocations) in steps {
        let mut pass =
            encoder.begin_compute_pass(&ComputePassDescriptor { label: Some(label), timestamp_writes: None });
        for c in &updated {
            pass.set_pipeline(pipeline[c.layers_in_uniform as usize]);
            pass.set_bind_group(0, &c.buffers.bind_group, &[0]);
            pass.dispatch_workgroups(invocations(c).div_ceil(64).max(1), 1, 1);
        }
    }
    drop(updated);
    cache.arena.record_box_copies(encoder, once.into_iter());
    for c in cache.objects.values_mut().filter(|c| c.stale) {
        // Node 0 is the root: its box bounds the whole deformed hull.
        encoder.copy_buffer_to_buffer(
            &c.buffers.deformed,
            16 * c.vertices as u64,
            bounds_buffer,
            c.bounds_slot as u64 * BOUNDS_BYTES,
            BOUNDS_BYTES,
        );
        c.stale = false;
        c.ready = true;
    }
}

/// What the trace of a view's objects needs (camera views and shadow views alike).
pub(crate) struct ViewTraces {
    /// Per traced object, in entry order (entry `k`'s parameters are at
    /// `k·512`): its object bind group and that group's dynamic offset (its
    /// shape's layout in the program arena, else 0), its tracer, and its
    /// hull's triangles where its start points are rasterised (its tracer's
    /// `decided` then has compiled).
    pub objects: Vec<(BindGroup, u32, Tracer, Option<RasterDraw>)>,
    /// The tracers' bind group 2 (the rasterised starts).
    pub starts_bind_group: BindGroup,
    /// The raster passes' view bind groups and images.
    pub raster: RasterView,
    pub raster_targets: RasterTargets,
    pub rects_bind_group: BindGroup,
    pub trace_bind_group: BindGroup,
    pub args: Buffer,
    /// Per deformed entry whose motion the view's prepass writes: its entry
    /// and its object's bind group with the previous stack
    /// (`deformation_motion.wgsl`, after the trace).
    pub deformation_motion: Vec<(usize, BindGroup)>,
    /// Camera views, while `NlstSettings::object_stats`: the per-object
    /// figures' counters (`object_stats.wgsl`, after the trace).
    pub object_stats: Option<super::object_stats::ViewObjectStats>,
}

/// What the `Core3d` pass does in a camera's view.
#[derive(Component)]
pub(crate) struct NlstViewPasses {
    pub traces: ViewTraces,
    pub composite_pipeline: CachedRenderPipelineId,
    pub composite_bind_group: BindGroup,
    /// Where the view has Bevy's depth, normal or motion vector prepass: the
    /// composite's prepass pipeline and its group 3 (the objects' motion).
    pub prepass: Option<(CachedRenderPipelineId, BindGroup)>,
}

/// Each object's placement when the last frame was prepared: motion vectors
/// are this frame's positions less those.
#[derive(Resource, Default)]
pub(crate) struct PreviousPlacements(EntityHashMap<Affine3A>);

/// What the shadow passes do in one of Bevy's shadow views (a directional
/// light's cascade, a point light's cube face, a spot light).
#[derive(Component)]
pub(crate) struct NlstShadowPasses {
    pub traces: ViewTraces,
    pub depth_bind_group: BindGroup,
}

/// Per-pixel outputs of a trace: hit (t, normal), info, owner (frame stamp,
/// slot), and where a view's prepass writes a deformation's motion, the hits'
/// rest points (else a stub).
#[derive(Clone)]
pub(crate) struct PixelBuffers {
    pixels: u64,
    hit: Buffer,
    info: Buffer,
    owner: Buffer,
    rest: Buffer,
}

impl PixelBuffers {
    fn new(device: &RenderDevice, pixels: u64) -> Self {
        let storage = BufferUsages::STORAGE;
        PixelBuffers {
            pixels,
            hit: new_buffer(device, "nlst_hit", pixels * 16, storage),
            info: new_buffer(device, "nlst_info", pixels * 16, storage),
            // Zeroed at creation: stamp 0 is never a frame's.
            owner: new_buffer(device, "nlst_owner", pixels * 8, storage),
            rest: new_buffer(device, "nlst_rest", 16, storage),
        }
    }

    /// The rest points' buffer at full size, from the first frame a view
    /// needs it.
    fn with_rest(&mut self, device: &RenderDevice) {
        if self.rest.size() < self.pixels * 16 {
            self.rest = new_buffer(device, "nlst_rest", self.pixels * 16, BufferUsages::STORAGE);
        }
    }

    fn bytes(&self) -> u64 {
        self.hit.size() + self.info.size() + self.owner.size() + self.rest.size()
    }
}

/// Per view: the buffers that outlive a frame and the view's frame stamp.
pub(crate) struct ViewBuffers {
    size: UVec2,
    capacity: u32,
    stamp: u32,
    /// A camera view's own; every shadow view's the same ([`ShadowBufferCache`]).
    pixels: PixelBuffers,
    params: Buffer,
    rects: Buffer,
    args: Buffer,
    count: Buffer,
    materials: Buffer,
    composite: StagedUniform<CompositeUniform>,
    shadow_depth: StagedUniform<ShadowDepthUniform>,
    /// The prepass's projections, and per entry its object's motion
    /// (`ObjectMotion` of `composite_prepass.wgsl`, [`OBJECT_MOTION_BYTES`]).
    motion: StagedUniform<PrepassMotion>,
    motions: Buffer,
    raster: RasterTargets,
    /// What `count` and `materials` hold, so they are written only when it
    /// changes.
    written_count: Option<u32>,
    written_materials: Vec<f32>,
    /// The trace parameters' words, kept from frame to frame: a fresh
    /// vector this large would be mapped (and page-faulted) anew each frame.
    params_words: Vec<u32>,
    /// The view's bind groups, kept while what they bind stays.
    groups: ViewBindGroups,
}

/// A view's bind groups ([`ViewBuffers::groups`]).
#[derive(Default)]
struct ViewBindGroups {
    rects: KeptBindGroup,
    trace: KeptBindGroup,
    starts: KeptBindGroup,
    raster_params: KeptBindGroup,
    raster_depths: KeptBindGroup,
    raster_list: KeptBindGroup,
    composite: KeptBindGroup,
    motion: KeptBindGroup,
    shadow_depth: KeptBindGroup,
}

#[derive(Resource, Default)]
pub(crate) struct ViewBufferCache(EntityHashMap<ViewBuffers>);

/// Shadow views' buffers: their own small ones, and one set of per-pixel
/// outputs that every shadow view traces into in turn (each its trace, then
/// its depth into the shadow map), told apart by a stamp per view and frame.
#[derive(Resource, Default)]
pub(crate) struct ShadowBufferCache {
    views: EntityHashMap<ViewBuffers>,
    pixels: Option<PixelBuffers>,
    stamp: u32,
}

fn new_buffer(device: &RenderDevice, label: &'static str, bytes: u64, usage: BufferUsages) -> Buffer {
    device.create_buffer(&BufferDescriptor {
        label: Some(label),
        size: bytes.max(16),
        usage,
        mapped_at_creation: false,
    })
}

impl ViewBuffers {
    /// Its buffers and their bytes (the uniforms counted as one each), the
    /// per-pixel outputs only where `own_pixels`.
    fn memory(&self, own_pixels: bool) -> (usize, u64) {
        let all = [&self.params, &self.rects, &self.args, &self.count, &self.materials];
        let uniforms =
            [self.composite.buffer(), self.shadow_depth.buffer()].iter().flatten().map(|b| b.size()).sum::<u64>();
        let pixels = if own_pixels { (4, self.pixels.bytes()) } else { (0, 0) };
        (
            all.len() + 2 + pixels.0,
            all.iter().map(|b| b.size()).sum::<u64>() + uniforms + pixels.1 + self.raster.bytes(),
        )
    }

    fn new(device: &RenderDevice, size: UVec2, capacity: u32, pixels: Option<PixelBuffers>) -> Self {
        let written = BufferUsages::STORAGE | BufferUsages::COPY_DST;
        let n = capacity as u64;
        ViewBuffers {
            size,
            capacity,
            stamp: 0,
            pixels: pixels.unwrap_or_else(|| PixelBuffers::new(device, size.x as u64 * size.y as u64)),
            params: new_buffer(device, "nlst_params", n * TRACE_PARAMS_BYTES, written | BufferUsages::UNIFORM),
            rects: new_buffer(device, "nlst_rects", n * 16, BufferUsages::STORAGE),
            args: new_buffer(device, "nlst_args", n * 12, BufferUsages::STORAGE | BufferUsages::INDIRECT),
            count: new_buffer(device, "nlst_count", 16, BufferUsages::UNIFORM | BufferUsages::COPY_DST),
            materials: new_buffer(device, "nlst_materials", n * 48, written),
            composite: StagedUniform::default(),
            shadow_depth: StagedUniform::default(),
            motion: StagedUniform::default(),
            motions: new_buffer(device, "nlst_motions", n * OBJECT_MOTION_BYTES, written),
            raster: RasterTargets::new(device, UVec2::ONE),
            written_count: None,
            written_materials: Vec::new(),
            params_words: Vec::new(),
            groups: ViewBindGroups::default(),
        }
    }
}

/// The pixels an object may cover in a view, to choose how its start points
/// are found: the screen rectangle of its culling bounds (the box around
/// every pose the GPU deforms its hull to), clipped to the view, and the
/// whole view where that box reaches a perspective eye's plane. Without
/// bounds (a deformation whose bound is not finite), its rest hull's
/// bounding sphere with the radius doubled, projected.
fn estimated_pixels(o: &super::extract::ExtractedObject, rest_sphere: ([f32; 3], f32), rays: &ViewRays) -> f32 {
    let size = rays.size.as_vec2();
    let pixels = size.x * size.y;
    let Some((centre, half)) = o.bounds else {
        let (centre, r) = world_sphere(o, rest_sphere);
        let depth = if rays.orthographic { 1.0 } else { (centre - rays.eye).dot(rays.forward) };
        // Reaching the eye's plane (or not finite): the whole view.
        if depth.is_nan() || (!rays.orthographic && depth <= r) {
            return pixels;
        }
        let r_px = r / depth * rays.projection.y_axis.y * 0.5 * size.y;
        return (std::f32::consts::PI * r_px * r_px).min(pixels);
    };
    let (mut lo, mut hi) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
    for corner in bounds_box(centre, half).corners() {
        let world = o.world_from_object.transform_point3(corner.as_vec3());
        let clip = rays.clip_from_world * world.extend(1.0);
        // Behind the eye's plane, or not finite.
        if clip.w.is_nan() || clip.w <= 0.0 {
            return pixels;
        }
        let ndc = clip.truncate().truncate() / clip.w;
        (lo, hi) = (lo.min(ndc), hi.max(ndc));
    }
    let extent = (hi.min(Vec2::ONE) - lo.max(Vec2::NEG_ONE)).max(Vec2::ZERO) * 0.5 * size;
    let area = extent.x * extent.y;
    if area.is_finite() { area } else { pixels }
}

/// Culling bounds (centre, half extents) as the core's box.
fn bounds_box(centre: Vec3, half: Vec3) -> nlst::math::Aabb {
    let (centre, half) = (centre.as_dvec3(), half.as_dvec3());
    nlst::math::Aabb { min: centre - half, max: centre + half }
}

/// Where an orthographic view's raster maps an object's depths
/// ([`GpuTraceParams::raster_depth_near`] and `raster_depth_span`): the
/// depths of its culling bounds' corners along the rays from the eye's
/// plane, in f64 (the object may lie far from the world's origin), with a
/// margin beyond f32's rounding of the same depths in `hull_raster.wgsl`,
/// and never before the plane the rays start on (the near plane). `None`
/// where it has no bounds or lies wholly before that plane: it is then not
/// rasterised.
fn orthographic_raster_depths(o: &super::extract::ExtractedObject, rays: &ViewRays) -> Option<[f32; 2]> {
    let (centre, half) = o.bounds?;
    let placement = nlst::glam::DAffine3::from_cols_array(&o.world_from_object.to_cols_array().map(f64::from));
    let (eye, forward) = (rays.eye.as_dvec3(), rays.forward.as_dvec3());
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for corner in bounds_box(centre, half).corners() {
        let depth = (placement.transform_point3(corner) - eye).dot(forward);
        (lo, hi) = (lo.min(depth), hi.max(depth));
    }
    let start = -f64::from((rays.view_from_clip * Vec4::new(0.0, 0.0, 1.0, 1.0)).z);
    let margin = 1e-4 * (hi - lo) + 1e-6 * (lo.abs() + hi.abs());
    let near = (lo - margin).max(start);
    let span = 2.0 * (hi + margin - near);
    (span.is_finite() && hi > start && (span as f32) > 0.0).then_some([near as f32, span as f32])
}

/// Whether a sphere (centre, radius) may reach inside `frustum`'s four side
/// planes (Bevy's own, as it culls meshes; not its near and far planes: a
/// shadow view's casters may lie toward the light, before its near plane).
/// False only where it lies wholly outside one of them (not for NaN).
fn across_sides(frustum: &ViewFrustum, (centre, radius): (Vec3, f32)) -> bool {
    let sides = &frustum.half_spaces[..ViewFrustum::NEAR_PLANE_IDX];
    !sides.iter().any(|h| h.normal_d().dot(centre.extend(1.0)) < -radius)
}

/// The sphere around an object's culling bounds, world space.
fn bounds_sphere(o: &super::extract::ExtractedObject) -> Option<(Vec3, f32)> {
    let (centre, half) = o.bounds?;
    Some(placed_sphere(o, centre, half.length()))
}

/// Around an object as it may be deformed, world space: its rest hull's
/// bounding sphere placed, the radius doubled for the deformation.
fn world_sphere(o: &super::extract::ExtractedObject, (centre, radius): ([f32; 3], f32)) -> (Vec3, f32) {
    placed_sphere(o, Vec3::from(centre), 2.0 * radius)
}

/// A sphere in the object's space placed in the world (its radius scaled by
/// the largest of the placement's scales).
fn placed_sphere(o: &super::extract::ExtractedObject, centre: Vec3, radius: f32) -> (Vec3, f32) {
    let m = o.world_from_object;
    let scale = m.matrix3.x_axis.length().max(m.matrix3.y_axis.length()).max(m.matrix3.z_axis.length());
    (m.transform_point3a(centre.into()).into(), radius * scale)
}

/// A view's rays as the tracer forms them (view_ray.wgsl), from the view's
/// own matrices.
struct ViewRays {
    size: UVec2,
    /// Where rays start: the eye (perspective), or the plane through it
    /// across the view (orthographic).
    eye: Vec3,
    forward: Vec3,
    right: Vec3,
    up: Vec3,
    projection: Mat4,
    view_from_clip: Mat4,
    clip_from_world: Mat4,
    orthographic: bool,
}

impl ViewRays {
    /// `None` for a view without pixels or an inverse projection.
    fn of(view: &ExtractedView, jitter: Option<&TemporalJitter>) -> Option<Self> {
        let size = UVec2::new(view.viewport.z, view.viewport.w);
        // Jittered as Bevy jitters the view uniform (TAA), so the traced pixels
        // sample where the meshes' do.
        let mut projection = view.clip_from_view;
        if let Some(jitter) = jitter {
            jitter.jitter_projection(&mut projection, size.as_vec2());
        }
        let view_from_clip = projection.inverse();
        if size.x == 0 || size.y == 0 || !view_from_clip.is_finite() {
            return None;
        }
        let world_from_view = view.world_from_view.affine();
        let clip_from_world = match (jitter, view.clip_from_world) {
            (None, Some(m)) => m,
            _ => projection * view.world_from_view.to_matrix().inverse(),
        };
        Some(ViewRays {
            size,
            eye: view.world_from_view.translation(),
            forward: Vec3::from(-world_from_view.z_axis).normalize(),
            right: Vec3::from(world_from_view.x_axis).normalize(),
            up: Vec3::from(world_from_view.y_axis).normalize(),
            projection,
            view_from_clip,
            clip_from_world,
            // Bevy's test for an orthographic projection.
            orthographic: projection.w_axis.w == 1.0,
        })
    }

    /// What every entry's trace parameters share in this view: all but the
    /// object's fields, which [`Placement::params`] fills in.
    fn template(&self, settings: &nlst::trace::TraceSettings, method: u32, stamp: u32) -> GpuTraceParams {
        let projection = self.projection;
        let tan_half_fov = 1.0 / projection.y_axis.y;
        // Orthographic pixels keep their width along the ray; a perspective
        // pixel's grows with the angle.
        let (pixel_angle, pixel_width) = if self.orthographic {
            (0.0, 2.0 / (projection.y_axis.y * self.size.y as f32))
        } else {
            (2.0 * tan_half_fov.atan() / self.size.y as f32, 0.0)
        };
        GpuTraceParams {
            eye: self.eye.to_array(),
            pixel_angle,
            forward: self.forward.to_array(),
            tan_half_fov,
            right: self.right.to_array(),
            aspect: projection.y_axis.y / projection.x_axis.x,
            up: self.up.to_array(),
            tolerance: settings.tolerance as f32,
            size: self.size.to_array(),
            max_steps: settings.max_steps,
            max_substeps: settings.max_substeps,
            hit_fraction: settings.hit_fraction as f32,
            fold_det: settings.fold_det as f32,
            object_size: 0.0,
            gradient_step: 0.0,
            method,
            step_factor: settings.step_factor as f32,
            slot: 0,
            bounds_slot: 0,
            stamp,
            orthographic: self.orthographic as u32,
            pixel_width,
            object_from_world: [0.0; 16],
            world_from_object: [0.0; 16],
            clip_from_world: self.clip_from_world.to_cols_array(),
            view_from_clip: self.view_from_clip.to_cols_array(),
            eye_object: [0.0; 3],
            raster_starts: 0,
            // Set by the caller for entries whose deformation's motion is written.
            write_rest: 0,
            clip_from_view: projection.to_cols_array(),
            first_in_view: 0,
            raster_depth_near: 0.0,
            raster_depth_span: 0.0,
        }
    }
}

/// What an object's trace parameters take from its placement alone, the
/// same in every view: taken once per frame, not once per view (a light's
/// four cascades trace every caster four times).
struct Placement {
    world_from_object: [f32; 16],
    object_from_world: [f32; 16],
    /// In f64, for the eye in the object's space (the object is rebased,
    /// docs/design.md).
    object_from_world_f64: nlst::glam::DAffine3,
}

impl Placement {
    fn of(o: &super::extract::ExtractedObject) -> Self {
        let world_from_object = Mat4::from(o.world_from_object);
        let f64_placement = nlst::glam::DAffine3::from_cols_array(&o.world_from_object.to_cols_array().map(f64::from));
        Placement {
            world_from_object: world_from_object.to_cols_array(),
            object_from_world: world_from_object.inverse().to_cols_array(),
            object_from_world_f64: f64_placement.inverse(),
        }
    }

    /// The trace parameters of view entry `k`, object `o` placed so, from
    /// the view's [`ViewRays::template`]; `raster_depths` where its start
    /// points are rasterised (`GpuTraceParams::raster_depth_near` and
    /// `raster_depth_span`, zero in a perspective view).
    fn params(
        &self,
        template: &GpuTraceParams,
        o: &super::extract::ExtractedObject,
        c: &CachedObject,
        k: usize,
        raster_depths: Option<[f32; 2]>,
    ) -> GpuTraceParams {
        let [raster_depth_near, raster_depth_span] = raster_depths.unwrap_or_default();
        GpuTraceParams {
            object_size: o.object_size,
            gradient_step: gpu_gradient_step(o.object_size as f64),
            slot: k as u32,
            bounds_slot: c.bounds_slot,
            object_from_world: self.object_from_world,
            world_from_object: self.world_from_object,
            eye_object: nlst::gpu::eye_through(template.eye, &self.object_from_world_f64),
            raster_starts: raster_depths.is_some() as u32,
            raster_depth_near,
            raster_depth_span,
            // Entries are traced in their order (pass.rs `encode_traces`).
            first_in_view: (k == 0) as u32,
            ..*template
        }
    }
}

/// What every view's preparation shares.
struct TraceContext<'a> {
    device: &'a RenderDevice,
    uploads: &'a mut FrameUploads,
    pipeline_cache: &'a PipelineCache,
    pipelines: &'a NlstPipelines,
    bounds: &'a Buffer,
    /// The program arena's bind group, where the view's method traces
    /// objects without layers by the undeformed tracer, which reads only
    /// what the arena holds.
    arena: Option<&'a BindGroup>,
    /// Bind groups made so far this frame ([`KeptBindGroup::get`]).
    bind_groups_made: usize,
}

/// Writes a view's trace parameters and makes its trace's bind groups.
/// `rasterised`: per object, whether its start points are rasterised (its
/// hull's triangles go with it).
fn view_traces(
    cx: &mut TraceContext,
    entry: &mut ViewBuffers,
    traced: &[(&super::extract::ExtractedObject, &CachedObject)],
    tracers: Vec<Tracer>,
    rasterised: Vec<bool>,
    params: &[u32],
) -> ViewTraces {
    let (device, pipeline_cache, pipelines) = (cx.device, cx.pipeline_cache, cx.pipelines);
    cx.uploads.write_words(device, &entry.params, 0, params);
    let count = traced.len() as u32;
    if entry.written_count != Some(count) {
        cx.uploads.write_words(device, &entry.count, 0, &[count, 0, 0, 0]);
        entry.written_count = Some(count);
    }
    let params_entry = Bound::BufferHead(&entry.params, NonZeroU64::new(TRACE_PARAMS_BYTES).expect("not zero"));
    let gpu = (device, pipeline_cache);
    let made = &mut cx.bind_groups_made;
    let groups = &mut entry.groups;
    let rects_bind_group = groups.rects.get(
        gpu,
        "nlst_rects",
        &pipelines.rects_layout,
        made,
        &[
            Bound::Buffer(&entry.params),
            Bound::Buffer(cx.bounds),
            Bound::Buffer(&entry.rects),
            Bound::Buffer(&entry.args),
            Bound::Buffer(&entry.count),
        ],
    );
    let trace_bind_group = groups.trace.get(
        gpu,
        "nlst_trace",
        &pipelines.trace_layout,
        made,
        &[
            params_entry,
            Bound::Buffer(&entry.pixels.hit),
            Bound::Buffer(&entry.pixels.info),
            Bound::Buffer(&entry.pixels.owner),
            Bound::Buffer(&entry.rects),
            Bound::Buffer(&entry.pixels.rest),
        ],
    );
    let arena = cx.arena;
    let objects: Vec<_> = traced
        .iter()
        .zip(tracers.into_iter().zip(rasterised))
        .map(|((_, c), (tracer, rasterised))| {
            let (group, offset) = match (arena, c.arena_offset) {
                (Some(group), Some(offset)) if !rasterised => (group, offset),
                _ => (&c.buffers.bind_group, 0),
            };
            (group.clone(), offset, tracer, rasterised.then(|| c.buffers.raster.clone()))
        })
        .collect();
    // The raster's images at the view's size only once the view rasterises.
    if objects.iter().any(|(.., raster)| raster.is_some()) && entry.raster.size != entry.size {
        entry.raster = RasterTargets::new(device, entry.size);
    }
    let targets = &entry.raster;
    let layouts = &pipelines.raster;
    let starts_bind_group =
        groups.starts.get(gpu, "nlst_raster_starts", &layouts.starts_layout, made, &targets.starts_bound());
    let raster = RasterView {
        params: groups.raster_params.get(
            gpu,
            "nlst_raster_params",
            &layouts.params_layout,
            made,
            &[params_entry, Bound::Buffer(&entry.rects)],
        ),
        depths: groups.raster_depths.get(
            gpu,
            "nlst_raster_depths",
            &layouts.depths_layout,
            made,
            &targets.depths_bound(),
        ),
        list: groups.raster_list.get(gpu, "nlst_raster_list", &layouts.list_layout, made, &targets.list_bound()),
    };
    ViewTraces {
        objects,
        starts_bind_group,
        raster,
        raster_targets: entry.raster.clone(),
        rects_bind_group,
        trace_bind_group,
        args: entry.args.clone(),
        deformation_motion: Vec::new(),
        object_stats: None,
    }
}

/// A camera view's per-object counters this frame and where they are read.
fn view_object_stats(
    device: &RenderDevice,
    queue: &RenderQueue,
    pipeline_cache: &PipelineCache,
    pipelines: &NlstPipelines,
    traced: &[(&super::extract::ExtractedObject, &CachedObject)],
) -> super::object_stats::ViewObjectStats {
    let size = (traced.len() * super::object_stats::OBJECT_STATS_WORDS * 4) as u64;
    // Each entry's trace timed where the device can (two u64 per entry).
    let times = device.features().contains(WgpuFeatures::TIMESTAMP_QUERY).then(|| {
        let query_set = device.wgpu_device().create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("nlst_object_times"),
            ty: wgpu::QueryType::Timestamp,
            count: 2 * traced.len() as u32,
        });
        let resolved = device.create_buffer(&BufferDescriptor {
            label: Some("nlst_object_times"),
            size: 16 * traced.len() as u64,
            usage: BufferUsages::QUERY_RESOLVE | BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        (query_set, resolved)
    });
    let times_size = times.as_ref().map_or(0, |(_, b)| b.size());
    let counts = device.create_buffer(&BufferDescriptor {
        label: Some("nlst_object_stats"),
        size,
        usage: BufferUsages::STORAGE | BufferUsages::COPY_SRC | BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    // One per frame: the last one may still be waiting to be mapped.
    let staging = device.create_buffer(&BufferDescriptor {
        label: Some("nlst_object_stats_staging"),
        size: size + times_size,
        usage: BufferUsages::MAP_READ | BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let bind_group = device.create_bind_group(
        "nlst_object_stats",
        &pipeline_cache.get_bind_group_layout(&pipelines.object_stats_layout),
        &BindGroupEntries::single(counts.as_entire_binding()),
    );
    let entities = traced.iter().map(|(o, _)| o.entity).collect();
    let period_ns = queue.get_timestamp_period();
    super::object_stats::ViewObjectStats { counts, staging, bind_group, entities, times, period_ns }
}

/// The trace settings, the defaults where the user's are invalid.
fn trace_settings(objects: &ExtractedSdfObjects) -> nlst::trace::TraceSettings {
    match objects.settings.trace_settings() {
        Ok(s) => s,
        Err(e) => {
            warn_once!("bevy_nlst: invalid NlstSettings ({e}); using the defaults");
            nlst::trace::TraceSettings::default()
        }
    }
}

/// What `prepare_views` reads of each view.
type ViewItems = (
    Entity,
    &'static ExtractedView,
    &'static ViewTarget,
    Option<&'static TemporalJitter>,
    Option<&'static PreviousViewData>,
);

#[allow(clippy::too_many_arguments)]
pub(crate) fn prepare_views(
    mut commands: Commands,
    views: Query<ViewItems, With<ExtractedCamera>>,
    objects: Res<ExtractedSdfObjects>,
    cache: Res<GpuObjectCache>,
    bounds: Res<ObjectBounds>,
    mut buffers: ResMut<ViewBufferCache>,
    shadow_buffers: Res<ShadowBufferCache>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
    mut uploads: ResMut<FrameUploads>,
    pipelines: Option<ResMut<NlstPipelines>>,
    mut pipeline_cache: ResMut<PipelineCache>,
    mut specializer: ResMut<SpecializedRenderPipelines<NlstPipelines>>,
    time: Res<RenderCpuTime>,
    view_keys: Res<ViewKeyCache>,
    mut previous: ResMut<PreviousPlacements>,
) {
    let _timed = time.scope();
    let (Some(mut pipelines), Some(bounds_buffer)) = (pipelines, bounds.buffer.as_ref()) else {
        return;
    };
    let method = trace_method::of(objects.settings.method.core()).unwrap_or(trace_method::NLST);
    buffers.0.retain(|e, _| views.contains(*e));
    let settings = trace_settings(&objects);
    let ready: Vec<(&super::extract::ExtractedObject, &CachedObject)> = objects
        .objects
        .iter()
        .filter_map(|o| cache.objects.get(&o.entity).filter(|c| c.ready).map(|c| (o, c)))
        .collect();
    let mut traced = Vec::with_capacity(ready.len());
    let (mut traces, mut made) = (0, 0);
    for (view_entity, view, target, jitter, previous_view) in &views {
        // What this view's camera sees (its render layers, its frustum).
        traced.clear();
        match objects.visible.get(&view.retained_view_entity.main_entity.id()) {
            Some(seen) => traced.extend(ready.iter().filter(|(o, _)| seen.binary_search(&o.entity).is_ok())),
            None => traced.extend(ready.iter()),
        }
        let rays = ViewRays::of(view, jitter);
        let Some(rays) = rays.filter(|_| !traced.is_empty()) else {
            commands.entity(view_entity).remove::<NlstViewPasses>();
            continue;
        };
        let size = rays.size;
        traces += traced.len();
        let count = traced.len() as u32;
        let entry = buffers
            .0
            .entry(view_entity)
            .or_insert_with(|| ViewBuffers::new(&device, size, count.next_power_of_two(), None));
        if entry.size != size || entry.capacity < count {
            let capacity = count.next_power_of_two().max(entry.capacity);
            *entry = ViewBuffers::new(&device, size, capacity, None);
        }
        entry.stamp = entry.stamp.wrapping_add(1).max(1);
        let (specialise, limit) = (objects.settings.specialise_programs, objects.settings.max_specialised_programs);
        let mut tracers: Vec<Tracer> = traced
            .iter()
            .map(|(_, c)| {
                let program = specialise.then_some((&c.program, limit));
                pipelines.trace_for(method, c.kinds, program, &mut pipeline_cache)
            })
            .collect();
        // NLST's start points rasterised, once the raster's pipelines and the
        // tracer without the walk (queued the first time one of its objects
        // is large enough) have compiled; until then the tracer walks the
        // hull. Per object, where its fragments' depths map to
        // (`GpuTraceParams::raster_depth_near`; in an orthographic view only
        // for an object with finite culling bounds in front of the rays' plane).
        let rasterise = objects.settings.rasterise_starts
            && method == trace_method::NLST
            && pipelines.raster.ready(&pipeline_cache).is_some();
        // Large enough on screen for the raster to pay (only speed depends on it).
        let min_pixels = objects.settings.rasterise_starts_min_pixels as f32;
        let raster_depths: Vec<Option<[f32; 2]>> = traced
            .iter()
            .zip(&mut tracers)
            .map(|((o, c), tracer)| {
                let depths = match (rasterise && c.kinds != 0, rays.orthographic) {
                    (false, _) => None,
                    (true, false) => Some([0.0; 2]),
                    (true, true) => orthographic_raster_depths(o, &rays),
                };
                let wanted = depths.is_some() && estimated_pixels(o, c.rest_sphere, &rays) >= min_pixels;
                if wanted {
                    *tracer = pipelines.with_decided(*tracer, &pipeline_cache);
                }
                let ready = tracer.decided.is_some_and(|id| pipeline_cache.get_compute_pipeline(id).is_some());
                depths.filter(|_| wanted && ready)
            })
            .collect();
        let rasterised: Vec<bool> = raster_depths.iter().map(Option::is_some).collect();
        // Lit as the view's meshes are: with their key (until Bevy has one, not drawn).
        let Some(view_key) = view_keys.get(&view.retained_view_entity) else {
            commands.entity(view_entity).remove::<NlstViewPasses>();
            continue;
        };
        // A deformation's own motion where the view has motion vectors, once
        // its pass has compiled and the object's previous stack is known.
        let motion_vectors =
            objects.settings.write_prepasses && view_key.contains(MeshPipelineKey::MOTION_VECTOR_PREPASS);
        let motion_ready = motion_vectors && pipelines.deformation_motion(&pipeline_cache).is_some();
        let deformation_motion: Vec<Option<&BindGroup>> = traced
            .iter()
            .map(|(_, c)| c.previous.as_ref().filter(|p| motion_ready && p.valid).map(|p| &p.bind_group))
            .collect();
        if deformation_motion.iter().any(Option::is_some) {
            entry.pixels.with_rest(&device);
        }
        let mut params = std::mem::take(&mut entry.params_words);
        params.clear();
        let mut materials: Vec<f32> = Vec::with_capacity(traced.len() * 12);
        let template = rays.template(&settings, method, entry.stamp);
        // The last base colour made linear: objects of one material follow
        // one another, and an sRGB colour's conversion is three powers.
        let mut linear: Option<(Color, [f32; 4])> = None;
        for (k, (o, c)) in traced.iter().enumerate() {
            let mut entry_params = Placement::of(o).params(&template, o, c, k, raster_depths[k]);
            entry_params.write_rest = deformation_motion[k].is_some() as u32;
            params.extend(entry_params.to_words());
            // `CompositeMaterial` of composite.wgsl: base colour, emissive,
            // (roughness, metallic, unlit, receives shadows).
            let m = &o.material;
            let base = match linear {
                Some((color, base)) if color == m.base_color => base,
                _ => linear.insert((m.base_color, m.base_color.to_linear().to_f32_array())).1,
            };
            materials.extend(base);
            materials.extend(m.emissive.to_f32_array());
            materials.extend([
                m.perceptual_roughness,
                m.metallic,
                m.unlit as u32 as f32,
                o.receives_shadows as u32 as f32,
            ]);
        }
        if entry.written_materials != materials {
            uploads.write_floats(&device, &entry.materials, 0, &materials);
            entry.written_materials = materials;
        }
        let debug = match objects.settings.debug_view {
            NlstDebugView::None | NlstDebugView::OnTop => 0,
            NlstDebugView::Normals => 1,
            NlstDebugView::Steps => 2,
            NlstDebugView::Flags => 3,
        };
        let composite = CompositeUniform {
            clip_from_world: rays.clip_from_world,
            view_from_clip: rays.view_from_clip,
            eye: rays.eye,
            orthographic: rays.orthographic as u32,
            forward: rays.forward,
            max_steps: settings.max_steps as f32,
            right: rays.right,
            flags: debug << 8,
            up: rays.up,
            stamp: entry.stamp,
            size,
            origin: view.viewport.xy(),
            samples: view_key.msaa_samples(),
            _pad0: 0,
            _pad1: 0,
            _pad2: 0,
        };
        entry.composite.write(&composite, &device, &mut uploads);
        let Some(composite_uniform) = entry.composite.buffer().cloned() else { continue };
        let key = CompositeKey {
            view: *view_key,
            format: target.main_texture_format(),
            depth_test: objects.settings.debug_view != NlstDebugView::OnTop,
            prepass: false,
        };
        let composite_pipeline = specializer.specialize(&pipeline_cache, &pipelines, key);
        let prepasses =
            MeshPipelineKey::DEPTH_PREPASS | MeshPipelineKey::NORMAL_PREPASS | MeshPipelineKey::MOTION_VECTOR_PREPASS;
        let prepass = (objects.settings.write_prepasses && view_key.intersects(prepasses)).then(|| {
            let key = CompositeKey { prepass: true, depth_test: true, ..key };
            // Where each object's points were a frame ago: as a map of this
            // frame's world (its rigid motion), its previous placement, and
            // whether its deformation's own motion was found (objects new
            // this frame: where they are).
            let motions: Vec<u32> = traced
                .iter()
                .zip(&deformation_motion)
                .flat_map(|((o, _), deformed)| {
                    let before = Mat4::from(previous.0.get(&o.entity).copied().unwrap_or(o.world_from_object));
                    let rigid = before * Mat4::from(o.world_from_object.inverse());
                    let matrices = rigid.to_cols_array().into_iter().chain(before.to_cols_array()).map(f32::to_bits);
                    matrices.chain([deformed.is_some() as u32, 0, 0, 0])
                })
                .collect();
            uploads.write_words(&device, &entry.motions, 0, &motions);
            let unjittered = view.clip_from_view * view.world_from_view.to_matrix().inverse();
            let motion = PrepassMotion {
                unjittered_clip_from_world: unjittered,
                previous_clip_from_world: previous_view.map_or(unjittered, |p| p.clip_from_world),
            };
            entry.motion.write(&motion, &device, &mut uploads);
            let motion_bind_group = entry.motion.buffer().map(|uniform| {
                entry.groups.motion.get(
                    (&device, &pipeline_cache),
                    "nlst_motion",
                    &pipelines.motion_layout,
                    &mut made,
                    &[Bound::Buffer(uniform), Bound::Buffer(&entry.motions), Bound::Buffer(&entry.pixels.rest)],
                )
            });
            (specializer.specialize(&pipeline_cache, &pipelines, key), motion_bind_group)
        });
        let prepass = prepass.and_then(|(id, group)| Some((id, group?)));
        let composite_bind_group = entry.groups.composite.get(
            (&device, &pipeline_cache),
            "nlst_composite",
            &pipelines.composite_layout,
            &mut made,
            &[
                Bound::Buffer(&composite_uniform),
                Bound::Buffer(&entry.pixels.hit),
                Bound::Buffer(&entry.pixels.info),
                Bound::Buffer(&entry.pixels.owner),
                Bound::Buffer(&entry.materials),
            ],
        );
        let mut cx = TraceContext {
            device: &device,
            uploads: &mut uploads,
            pipeline_cache: &pipeline_cache,
            pipelines: &pipelines,
            bounds: bounds_buffer,
            arena: cache.arena.bind_group_for(method),
            bind_groups_made: 0,
        };
        let mut traces = view_traces(&mut cx, entry, &traced, tracers, rasterised, &params);
        made += cx.bind_groups_made;
        entry.params_words = params;
        if objects.settings.object_stats && !traced.is_empty() && pipelines.object_stats(&pipeline_cache).is_some() {
            traces.object_stats = Some(view_object_stats(&device, &queue, &pipeline_cache, &pipelines, &traced));
        }
        traces.deformation_motion = deformation_motion
            .iter()
            .enumerate()
            .filter_map(|(k, group)| group.map(|group| (k, group.clone())))
            .collect();
        time.add_specialised(std::mem::take(&mut pipelines.specialised_in_use));
        time.add_rasterised(traces.objects.iter().filter(|(.., raster)| raster.is_some()).count());
        commands.entity(view_entity).insert(NlstViewPasses {
            traces,
            composite_pipeline,
            composite_bind_group,
            prepass,
        });
    }
    // This frame's placements are the next frame's previous ones.
    previous.0.clear();
    previous.0.extend(objects.objects.iter().map(|o| (o.entity, o.world_from_object)));
    time.add_traces(traces);
    time.add_bind_groups_made(made);
    let views = buffers.0.values().map(|b| b.memory(true));
    let shadow_views = shadow_buffers.views.values().map(|b| b.memory(false));
    let shadow_pixels = shadow_buffers.pixels.iter().map(|p| (4, p.bytes()));
    // Shared buffers once.
    let mut counted = HashSet::new();
    let objects = cache.objects.values().chain(cache.parked.values()).map(|c| match (&c.previous, c.shared) {
        (Some(p), _) => (OBJECT_BUFFERS + 1, c.buffers.bytes + p.buffer.size()),
        (None, Some(k)) if !counted.insert(k) => (0, 0),
        (None, _) => (OBJECT_BUFFERS, c.buffers.bytes),
    });
    let shared = (1, bounds_buffer.size());
    let (count, bytes) = views
        .chain(shadow_views)
        .chain(shadow_pixels)
        .chain(objects)
        .chain([shared, cache.arena.memory()])
        .fold((0, 0), |(n, b), (m, c)| (n + m, b + c));
    time.set_gpu_memory(count, bytes);
    time.set_program_arena_builds(cache.arena.builds());
}

/// Every shadow view's trace of the objects that cast shadows into it: its
/// rays from the view's own matrices (orthographic for a directional light's
/// cascade, perspective for point and spot lights), the hull walked (no
/// raster), the hits' depth written into the shadow map by the shadow passes.
/// A directional light's rays start behind the objects nearest the light, as
/// Bevy draws the meshes there without clipping their depth.
#[allow(clippy::too_many_arguments)]
pub(crate) fn prepare_shadow_views(
    mut commands: Commands,
    views: Query<(Entity, &ExtractedView, Option<&RenderLayers>), With<ShadowView>>,
    objects: Res<ExtractedSdfObjects>,
    cache: Res<GpuObjectCache>,
    bounds: Res<ObjectBounds>,
    mut buffers: ResMut<ShadowBufferCache>,
    device: Res<RenderDevice>,
    mut uploads: ResMut<FrameUploads>,
    pipelines: Option<ResMut<NlstPipelines>>,
    mut pipeline_cache: ResMut<PipelineCache>,
    time: Res<RenderCpuTime>,
) {
    let _timed = time.scope();
    let (Some(mut pipelines), Some(bounds_buffer)) = (pipelines, bounds.buffer.as_ref()) else { return };
    let buffers = &mut *buffers;
    buffers.views.retain(|e, _| views.contains(*e));
    let casting: Vec<(&super::extract::ExtractedObject, &CachedObject)> = objects
        .objects
        .iter()
        .filter(|o| o.casts_shadows)
        .filter_map(|o| cache.objects.get(&o.entity).filter(|c| c.ready).map(|c| (o, c)))
        .collect();
    if casting.is_empty() || !objects.settings.cast_shadows {
        for (entity, ..) in &views {
            commands.entity(entity).remove::<NlstShadowPasses>();
        }
        return;
    }
    if views.is_empty() {
        return;
    }
    // One set of per-pixel outputs, as large as the largest shadow view.
    let most = views.iter().map(|(_, v, _)| v.viewport.z as u64 * v.viewport.w as u64).max().unwrap_or(0);
    if buffers.pixels.as_ref().is_none_or(|p| p.pixels < most) {
        buffers.pixels = Some(PixelBuffers::new(&device, most));
        // Views made with the old ones hold them: make them anew.
        buffers.views.clear();
    }
    let Some(pixels) = buffers.pixels.clone() else { return };
    let method = trace_method::of(objects.settings.method.core()).unwrap_or(trace_method::NLST);
    let settings = trace_settings(&objects);
    let (specialise, limit) = (objects.settings.specialise_programs, objects.settings.max_specialised_programs);
    // Each caster's sphere around its culling bounds, once for all views.
    let spheres: Vec<Option<(Vec3, f32)>> = casting.iter().map(|(o, _)| bounds_sphere(o)).collect();
    // And its placement, and its tracer once a view traces it: the same in
    // every view.
    let placements: Vec<Placement> = casting.iter().map(|(o, _)| Placement::of(o)).collect();
    let mut caster_tracers: Vec<Option<Tracer>> = vec![None; casting.len()];
    let (mut traced, mut traced_spheres) = (Vec::with_capacity(casting.len()), Vec::with_capacity(casting.len()));
    // Which casters `traced` holds (indices into `casting`).
    let mut traced_casters = Vec::with_capacity(casting.len());
    let (mut traces, mut made) = (0, 0);
    for (view_entity, view, layers) in &views {
        let rays = ViewRays::of(view, None);
        // The objects in the light's render layers, and of those with
        // culling bounds (all but a deformed one whose bound is not finite)
        // only those across the view.
        traced.clear();
        traced_spheres.clear();
        traced_casters.clear();
        let layers = layers.cloned().unwrap_or_default();
        let frustum = rays.as_ref().map(|r| ViewFrustum::from_clip_from_world(&r.clip_from_world));
        for (k, (&(o, c), &sphere)) in casting.iter().zip(&spheres).enumerate() {
            if o.layers.intersects(&layers) && sphere.is_none_or(|b| frustum.is_none_or(|f| across_sides(&f, b))) {
                traced.push((o, c));
                traced_spheres.push(sphere);
                traced_casters.push(k);
            }
        }
        let Some(mut rays) = rays.filter(|_| !traced.is_empty()) else {
            commands.entity(view_entity).remove::<NlstShadowPasses>();
            continue;
        };
        if rays.orthographic {
            // Rays from behind every object's near side, not the near plane.
            let near = -(rays.view_from_clip * Vec4::new(0.0, 0.0, 1.0, 1.0)).z;
            let behind = traced
                .iter()
                .zip(&traced_spheres)
                .map(|((o, c), sphere)| {
                    let (centre, r) = sphere.unwrap_or_else(|| world_sphere(o, c.rest_sphere));
                    near - (centre - rays.eye).dot(rays.forward) + 2.0 * r
                })
                .fold(0.0f32, f32::max);
            if behind.is_finite() {
                rays.eye -= rays.forward * behind;
            }
        }
        traces += traced.len();
        let count = traced.len() as u32;
        let entry = buffers
            .views
            .entry(view_entity)
            .or_insert_with(|| ViewBuffers::new(&device, rays.size, count.next_power_of_two(), Some(pixels.clone())));
        if entry.size != rays.size || entry.capacity < count {
            let capacity = count.next_power_of_two().max(entry.capacity);
            *entry = ViewBuffers::new(&device, rays.size, capacity, Some(pixels.clone()));
        }
        buffers.stamp = buffers.stamp.wrapping_add(1).max(1);
        entry.stamp = buffers.stamp;
        let tracers: Vec<Tracer> = traced_casters
            .iter()
            .map(|&k| {
                *caster_tracers[k].get_or_insert_with(|| {
                    let program = specialise.then_some((&casting[k].1.program, limit));
                    pipelines.trace_for(method, casting[k].1.kinds, program, &mut pipeline_cache)
                })
            })
            .collect();
        let mut params = std::mem::take(&mut entry.params_words);
        params.clear();
        let template = rays.template(&settings, method, entry.stamp);
        for (k, ((o, c), &caster)) in traced.iter().zip(&traced_casters).enumerate() {
            params.extend(placements[caster].params(&template, o, c, k, None).to_words());
        }
        let shadow_depth = ShadowDepthUniform {
            clip_from_world: rays.clip_from_world,
            view_from_clip: rays.view_from_clip,
            eye: rays.eye,
            orthographic: rays.orthographic as u32,
            forward: rays.forward,
            stamp: entry.stamp,
            right: rays.right,
            _pad0: 0,
            up: rays.up,
            _pad1: 0,
            size: rays.size,
            _pad2: UVec2::ZERO,
        };
        entry.shadow_depth.write(&shadow_depth, &device, &mut uploads);
        let Some(uniform) = entry.shadow_depth.buffer() else { continue };
        let depth_bind_group = entry.groups.shadow_depth.get(
            (&device, &pipeline_cache),
            "nlst_shadow_depth",
            &pipelines.shadow_depth_layout,
            &mut made,
            &[
                Bound::Buffer(uniform),
                Bound::Buffer(&entry.pixels.hit),
                Bound::Buffer(&entry.pixels.info),
                Bound::Buffer(&entry.pixels.owner),
            ],
        );
        let mut cx = TraceContext {
            device: &device,
            uploads: &mut uploads,
            pipeline_cache: &pipeline_cache,
            pipelines: &pipelines,
            bounds: bounds_buffer,
            arena: cache.arena.bind_group_for(method),
            bind_groups_made: 0,
        };
        let rasterised = vec![false; traced.len()];
        let traces = view_traces(&mut cx, entry, &traced, tracers, rasterised, &params);
        made += cx.bind_groups_made;
        entry.params_words = params;
        commands.entity(view_entity).insert(NlstShadowPasses { traces, depth_bind_group });
    }
    // Counted for camera views only.
    pipelines.specialised_in_use = 0;
    time.add_shadow_traces(traces);
    time.add_bind_groups_made(made);
}

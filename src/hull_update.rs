//! Main world, each frame: for the objects whose inputs changed (Bevy's change
//! detection, no comparing of stacks), either re-encode the deformer stack (a
//! new pose of the same layers: a few hundred floats, the GPU re-deforms the
//! hull) or choose the hull's triangles anew (the shape, its detail or the set
//! of layers changed). A transform is not an input: rays are moved into the
//! object's space on the GPU, so a rigid move costs nothing here.

use std::collections::{HashMap, HashSet};
use std::sync::Arc;

use bevy::camera::primitives::Aabb;
use bevy::prelude::*;
use bevy::tasks::{AsyncComputeTaskPool, ComputeTaskPool, Task, futures::check_ready};
use nlst::deform::{DeformStack, Deformer, MovedVolumes};
use nlst::glam::DVec3;
use nlst::gpu::{GpuObject, GpuStack};
use nlst::hull::{ChosenFor, DeformedHull, HullSettings, RestHull};
use nlst::sdf::SdfProgram;

use crate::asset::Sdf;
use crate::components::{ComputedSdfHull, DeformationHull, DeformerOf, SdfDeformer, SdfShape, ShapeDeformers};
use crate::settings::{NlstMethod, NlstSettings};
use crate::settling::SettlingHulls;
use crate::shared_hulls::SharedHulls;

/// Frames a deformed object's layers stay unchanged before its triangles
/// are chosen again for the pose it keeps (docs/design.md, "Settled
/// objects"): those are chosen for one pose, so an object only gets them once
/// it has stopped moving, and loses them when it moves again.
pub const SETTLE_FRAMES: u32 = 30;

/// What the last build of a hull used and produced.
#[derive(Clone, Debug)]
pub(crate) struct HullState {
    asset: AssetId<Sdf>,
    hull_detail: f32,
    method: NlstMethod,
    rest: Option<Arc<RestHull>>,
    /// The encoded object (shape, hull topology, the stack at the last
    /// topology build); `None` when it could not be built.
    pub(crate) gpu: Option<Arc<GpuObject>>,
    /// The current deformer parameters (they fit `gpu`'s stack layout).
    pub(crate) stack: Arc<GpuStack>,
    /// The same stack as the core's deformation (CPU queries: ray casts and
    /// picking, `ray_cast.rs`).
    pub(crate) deformation: Arc<DeformStack>,
    /// Whether `deformation` has layers: read for every object each frame,
    /// so kept beside the state rather than behind the `Arc`, whose
    /// allocations lie scattered once many shapes are meshed (a cache miss
    /// an object).
    layered: bool,
    /// The deformed hull of the last topology build, deformed by the stack of
    /// [`Self::hull_stack_generation`]; later poses re-deform it on demand.
    pub(crate) hull: Option<Arc<DeformedHull>>,
    pub(crate) hull_stack_generation: u64,
    /// The box around [`Self::hull`]'s rest vertices: each pose's culling
    /// bounds are the stack's image of it (`DeformStack::image_bound`).
    pub(crate) hull_rest_box: nlst::math::Aabb,
    /// Where the shape lies far from its own origin: the origin it is traced
    /// from and its program there (docs/design.md, "Rebased objects"). The
    /// rest hull, `gpu`, `stack`, `deformation` and `hull` are all in that
    /// space; the object's placement gains the translation by it.
    pub(crate) rebased: Option<(DVec3, Arc<SdfProgram>)>,
    /// A rebased shape's weight volumes moved into that space, reused while
    /// its skins keep them (`DeformStack::moved_by_reusing`).
    moved_volumes: MovedVolumes,
    /// Earlier encodings of a stack with weight volumes, each with its
    /// `fixed_generation`: a new pose of the same volumes is written over
    /// one that nothing else holds any more (`GpuStack::repose`), not
    /// encoded and allocated whole (docs/design.md, "Buffers").
    spare_stacks: Vec<(u64, Arc<GpuStack>)>,
    /// Rest-space size of the shape (its bounds diagonal).
    pub(crate) object_size: f32,
    pub(crate) triangles: usize,
    /// Whether the triangles were chosen for this pose alone (the object had
    /// settled: its layers unchanged for [`SETTLE_FRAMES`]).
    pub(crate) coarse: bool,
    /// While `coarse`: the triangles it moved with, which its next pose
    /// takes back at once instead of choosing them again.
    any_pose: Option<KeptBuild>,
    /// The frame its stack last changed (a new pose or a new build).
    changed_frame: u32,
    pub(crate) generation: u64,
    pub(crate) stack_generation: u64,
    /// Changes when the stack's `fixed` floats (weight volumes) may have:
    /// a new pose of the same volumes leaves it, so the render world writes
    /// only the posed floats.
    pub(crate) fixed_generation: u64,
    pub(crate) error: Option<String>,
    /// CPU time of the object's last update (a topology build or a re-encoded
    /// pose), ms.
    pub(crate) update_ms: f64,
}

/// A layered object's new state, waiting for its triangles to be chosen for
/// its layers (after the loop over the objects, in parallel with others').
struct LayeredBuild {
    entity: Entity,
    state: HullState,
    rest: Arc<RestHull>,
    decimated: Option<Arc<RestHull>>,
    settings: HullSettings,
    /// The program the hulls are built from (the rebased one where there is one).
    program: SdfProgram,
    /// CPU time of the object's update before the choice, ms.
    prepared_ms: f64,
}

impl LayeredBuild {
    /// The decimated rest hull subdivided where the pose bends it, and where
    /// an edge is long (so that it holds the poses to come); the meshed one
    /// where that leaves an edge beyond its bound, and for a skin that may
    /// move (the decimated one only once it settles).
    /// With its encoding, and the CPU time of both, ms.
    fn choose(&self) -> (DeformedHull, GpuObject, f64) {
        let start = std::time::Instant::now();
        let stack = &*self.state.deformation;
        let decimated = self.decimated.as_deref();
        let hull = DeformedHull::on_fewest(&self.rest, decimated, stack, &self.settings, ChosenFor::AnyPose);
        let gpu = GpuObject::encode(&self.program, stack, &hull);
        (hull, gpu, ms_since(start))
    }
}

/// A layered build done: the build, its triangles and encoding, and their
/// CPU time, ms.
type ChosenBuild = (LayeredBuild, DeformedHull, GpuObject, f64);

/// New objects with layers whose first triangles are being chosen on Bevy's
/// async compute task pool (each is drawn once they are done, as a new
/// shape's objects are once it is meshed), and those whose first build was
/// just taken, posed anew in the next frame (they may have moved meanwhile).
#[derive(Resource, Default)]
pub(crate) struct FirstBuilds {
    /// The builds under way, with the shape each was started from.
    building: HashMap<Entity, (AssetId<Sdf>, Task<ChosenBuild>)>,
    taken: HashSet<Entity>,
}

impl FirstBuilds {
    fn is_building(&self, entity: Entity) -> bool {
        !self.building.is_empty() && self.building.contains_key(&entity)
    }

    fn was_taken(&self, entity: Entity) -> bool {
        !self.taken.is_empty() && self.taken.contains(&entity)
    }

    fn start(&mut self, build: LayeredBuild) {
        let (entity, asset) = (build.entity, build.state.asset);
        let task = AsyncComputeTaskPool::get().spawn(async move {
            let (hull, gpu, ms) = build.choose();
            (build, hull, gpu, ms)
        });
        self.building.insert(entity, (asset, task));
    }

    /// Drops (cancels) the builds started from shape `id`, which changed or
    /// went: their objects start again from what it is now.
    fn forget(&mut self, id: AssetId<Sdf>) {
        if !self.building.is_empty() {
            self.building.retain(|_, (asset, _)| *asset != id);
        }
    }

    /// The builds done (the caller drops those whose object went or changed).
    fn take_finished(&mut self) -> Vec<ChosenBuild> {
        let mut done = Vec::new();
        self.building.retain(|_, (_, task)| match task.is_finished().then(|| check_ready(task)).flatten() {
            Some(built) => {
                done.push(built);
                false
            }
            None => true,
        });
        done
    }
}

/// The triangles a settled object moved with and their encoding, kept for
/// its next move.
#[derive(Clone, Debug)]
struct KeptBuild {
    gpu: Arc<GpuObject>,
    hull: Arc<DeformedHull>,
    hull_stack_generation: u64,
    hull_rest_box: nlst::math::Aabb,
    triangles: usize,
}

impl HullState {
    /// Takes a topology build's hull and encoding (of its stack now).
    fn take_build(&mut self, entity: Entity, (hull, gpu): (Arc<DeformedHull>, Arc<GpuObject>)) {
        warn_dropped(entity, &hull);
        self.triangles = hull.triangles.len();
        self.hull_rest_box = nlst::math::Aabb::from_points(hull.rest.iter().copied());
        self.gpu = Some(gpu);
        self.hull = Some(hull);
    }

    /// Swaps in triangles chosen for the pose the object holds (`built`,
    /// from its stack of now), keeping those it moved with.
    fn take_settled(&mut self, entity: Entity, built: crate::settling::SettledBuild) {
        warn_dropped(entity, &built.hull);
        let (Some(gpu), Some(hull)) = (self.gpu.clone(), self.hull.clone()) else { return };
        self.any_pose = Some(KeptBuild {
            gpu,
            hull,
            hull_stack_generation: self.hull_stack_generation,
            hull_rest_box: self.hull_rest_box,
            triangles: self.triangles,
        });
        self.triangles = built.hull.triangles.len();
        self.hull_rest_box = nlst::math::Aabb::from_points(built.hull.rest.iter().copied());
        self.gpu = Some(Arc::new(built.gpu));
        self.hull = Some(Arc::new(built.hull));
        self.hull_stack_generation = self.stack_generation;
        self.coarse = true;
        self.generation += 1;
    }

    /// A settled object about to move: takes back the triangles it moved
    /// with (chosen for any pose), if it kept them.
    fn take_back_any_pose(&mut self) -> bool {
        let Some(kept) = self.any_pose.take() else { return false };
        self.gpu = Some(kept.gpu);
        self.hull = Some(kept.hull);
        self.hull_stack_generation = kept.hull_stack_generation;
        self.hull_rest_box = kept.hull_rest_box;
        self.triangles = kept.triangles;
        self.coarse = false;
        self.generation += 1;
        true
    }

    /// The origin the object is traced from in its shape's space (zero where
    /// it is not rebased).
    pub(crate) fn origin(&self) -> DVec3 {
        self.rebased.as_ref().map_or(DVec3::ZERO, |(o, _)| *o)
    }

    /// The encoding of `stack`, a new pose of this object's layers (checked
    /// by `DeformStack::validate_pose_of`), if it fits the object's GPU
    /// layout; `fixed_generation` moved where it brings other weight
    /// volumes, and the stack it replaces kept as a spare. Of the same
    /// volumes, a spare that nothing else holds (the render world lets go
    /// of an encoding a frame or two later) is re-posed in place.
    fn encode_pose(&mut self, stack: &DeformStack) -> Option<Arc<GpuStack>> {
        let keeps = stack.keeps_volumes_of(&self.deformation);
        let generation = self.fixed_generation;
        let reposed = keeps
            .then(|| {
                let i = self
                    .spare_stacks
                    .iter_mut()
                    .position(|(g, spare)| *g == generation && Arc::get_mut(spare).is_some_and(|s| s.repose(stack)))?;
                Some(self.spare_stacks.swap_remove(i).1)
            })
            .flatten();
        let encoded = reposed.unwrap_or_else(|| Arc::new(GpuStack::encode(stack)));
        if !self.gpu.as_ref().is_some_and(|g| g.stack_fits(&encoded)) {
            return None;
        }
        if !keeps {
            // Other volumes: the spares hold the old ones.
            self.fixed_generation += 1;
            self.spare_stacks.clear();
        } else if !self.stack.fixed.is_empty() {
            // Two spares: the render world may still hold the last two.
            self.spare_stacks.push((generation, self.stack.clone()));
            if self.spare_stacks.len() > 2 {
                self.spare_stacks.remove(0);
            }
        }
        Some(encoded)
    }
}

fn hull_settings(hull: &DeformationHull, sdf: &Sdf, detail: f32) -> HullSettings {
    let scale = if detail.is_finite() && detail > 0.0 { detail as f64 } else { 1.0 };
    let cells = (hull.cells as f64 * scale).clamp(4.0, 200.0);
    HullSettings {
        cell_size: Some(sdf.program().size() / cells),
        max_levels: hull.max_levels.min(8),
        error_fraction: if hull.error_fraction.is_finite() && hull.error_fraction > 0.0 {
            hull.error_fraction as f64
        } else {
            0.5
        },
        ..HullSettings::default()
    }
}

/// The shape's layers in order (none for [`NlstMethod::Undeformed`]), in the
/// shape's own space: its transform is applied to rays, not to the hull.
fn gather_stack(layers: Option<&ShapeDeformers>, deformers: &Query<&SdfDeformer>, method: NlstMethod) -> DeformStack {
    let mut found: Vec<(i32, Entity, &Deformer)> = layers
        .filter(|_| method != NlstMethod::Undeformed)
        .map(|l| {
            l.entities().iter().filter_map(|&e| deformers.get(e).ok().map(|d| (d.order, e, &d.deformer))).collect()
        })
        .unwrap_or_default();
    found.sort_by_key(|(order, e, _)| (*order, *e));
    DeformStack::new(found.into_iter().map(|(_, _, d)| d.clone()).collect())
}

/// A shape's inputs with their change ticks, and what is built from them.
type ShapeInputs<'a> = (
    Entity,
    Ref<'a, SdfShape>,
    Ref<'a, DeformationHull>,
    &'a mut ComputedSdfHull,
    Option<Ref<'a, ShapeDeformers>>,
    Option<&'a mut Aabb>,
);

/// Updates the hulls and stacks of objects whose inputs changed.
#[allow(clippy::too_many_arguments)]
pub fn update_hulls(
    sdfs: Res<Assets<Sdf>>,
    mut asset_events: MessageReader<AssetEvent<Sdf>>,
    mut shapes: Query<ShapeInputs>,
    changed_deformers: Query<&DeformerOf, Changed<SdfDeformer>>,
    mut detached: RemovedComponents<ShapeDeformers>,
    deformers: Query<&SdfDeformer>,
    settings: Res<NlstSettings>,
    mut frames: Local<u32>,
    mut diagnostics: ResMut<NlstDiagnostics>,
    effector_times: Res<EffectorTimes>,
    mut shared_hulls: ResMut<SharedHulls>,
    mut settling: ResMut<SettlingHulls>,
    mut first_builds: ResMut<FirstBuilds>,
    mut commands: Commands,
) {
    // This system's own frame count: an object settles after SETTLE_FRAMES
    // of its runs without a change of layers.
    *frames = frames.wrapping_add(1);
    let frame = *frames;
    let start = std::time::Instant::now();
    let (mut rebuilt, mut restacked) = (0, 0);
    let mut modified: HashSet<AssetId<Sdf>> = HashSet::new();
    // Shapes drawn that changed (a sculpt, a reload): meshed again in this
    // frame, so that the change shows in it.
    let mut redrawn: HashSet<AssetId<Sdf>> = HashSet::new();
    for event in asset_events.read() {
        match event {
            AssetEvent::Modified { id } | AssetEvent::LoadedWithDependencies { id } => {
                modified.insert(*id);
                if shared_hulls.forget(*id) {
                    redrawn.insert(*id);
                }
                first_builds.forget(*id);
            }
            AssetEvent::Removed { id } | AssetEvent::Unused { id } => {
                shared_hulls.forget(*id);
                first_builds.forget(*id);
            }
            AssetEvent::Added { .. } => {}
        }
    }
    shared_hulls.built = 0;
    // Shapes meshed off the main thread since the last frame: their objects
    // are built now.
    let meshed_ms = shared_hulls.take_finished();
    let mut layered: Vec<LayeredBuild> = Vec::new();
    let mut moved: HashSet<Entity> = changed_deformers.iter().map(|d| d.0).collect();
    moved.extend(detached.read());
    for (entity, shape, hull, mut computed, layers, mut bounds) in &mut shapes {
        // A new object's first build under way: drawn once it is done.
        if computed.state.is_none() && first_builds.is_building(entity) {
            continue;
        }
        // The handle's id lies behind its `Arc` (a cache miss an object once
        // many shapes are drawn): read only where it may differ from the
        // state's, or its asset may have changed.
        let recheck = shape.is_changed() || computed.is_changed() || !modified.is_empty();
        let id = recheck.then(|| shape.0.id());
        let asset_changed = shape.is_changed() || id.is_some_and(|id| modified.contains(&id));
        let (rest_stale, method_changed) = match computed.state.as_ref() {
            None => (true, true),
            Some(s) => (
                asset_changed
                    || id.is_some_and(|id| s.asset != id)
                    || s.hull_detail != settings.hull_detail
                    || hull.is_changed()
                    || shared_hulls.is_waiting(entity),
                s.method != settings.method,
            ),
        };
        let posed = moved.contains(&entity)
            || layers.as_ref().is_some_and(|l| l.is_changed())
            || first_builds.was_taken(entity);
        // A deformed object that has stopped moving gets coarse triangles
        // chosen for its pose, off the main thread (`crate::settling`); one
        // that moves again gives them up at once.
        if !posed
            && !rest_stale
            && !method_changed
            && let Some(state) = computed.state.as_ref()
            && !state.coarse
            && state.layered
            && frame.wrapping_sub(state.changed_frame) >= SETTLE_FRAMES
            && !settling.contains(entity)
        {
            let id = shape.0.id();
            if let (Some(sdf), Some(rest), Some(_)) = (sdfs.get(id), state.rest.clone(), state.gpu.as_ref()) {
                let hull_settings = hull_settings(&hull, sdf, settings.hull_detail);
                // Without its shape's decimated hull (its asset changed,
                // and the rebuild that follows drops this build) it settles
                // on the meshed one.
                let decimated = shared_hulls.find(id, &hull_settings).and_then(|h| h.decimated());
                let program = state.rebased.as_ref().map_or(sdf.program(), |(_, p)| &**p).clone();
                let generations = (state.generation, state.stack_generation);
                let stack = state.deformation.clone();
                settling.start(entity, generations, hull_settings, program, rest, decimated, stack);
            }
            continue;
        }
        let stack_stale = rest_stale || method_changed || posed;
        if !stack_stale {
            continue;
        }
        let id = shape.0.id();
        let Some(sdf) = sdfs.get(id) else { continue };
        let object_start = std::time::Instant::now();
        let origin = sdf.program().rebase_origin();
        let stack = gather_stack(layers.as_deref(), &deformers, settings.method);
        let mut moved_volumes =
            computed.state.as_mut().map(|s| std::mem::take(&mut s.moved_volumes)).unwrap_or_default();
        let stack = match origin {
            Some(o) => stack.moved_by_reusing(-o, &mut moved_volumes),
            None => stack,
        };
        // The same layers in a new pose: only the parameters travel (a
        // settled object first takes back the triangles it moved with: its
        // own were chosen for the settled pose alone).
        if !rest_stale
            && let Some(state) = computed.state.as_mut()
            && state.gpu.is_some()
            && stack.validate_pose_of(&state.deformation).is_ok()
            && (!state.coarse || state.take_back_any_pose())
            && let Some(encoded) = state.encode_pose(&stack)
        {
            state.stack = encoded;
            state.deformation = Arc::new(stack);
            state.moved_volumes = moved_volumes;
            state.stack_generation += 1;
            state.changed_frame = frame;
            state.method = settings.method;
            set_culling_bounds(&mut commands, entity, bounds.as_deref_mut(), culling_bounds(state));
            state.update_ms = ms_since(object_start);
            restacked += 1;
            continue;
        }
        let hull_settings = hull_settings(&hull, sdf, settings.hull_detail);
        // The rest hull depends on the shape and the detail only: shared by
        // every object of the shape, meshed once; off the main thread for a
        // shape new to the scene, the object drawn as it was (or not yet)
        // until it is done.
        let background = settings.build_hulls_in_background && !redrawn.contains(&id);
        let undeformed = stack.layers.is_empty();
        let Some(shared) = shared_hulls.get(entity, id, sdf, &hull_settings, background, undeformed) else {
            if let Some(state) = computed.state.as_mut() {
                state.moved_volumes = moved_volumes;
            }
            continue;
        };
        let encoded = GpuStack::encode(&stack);
        let previous = computed.state.as_ref();
        let (generation, stack_generation) = previous.map_or((0, 0), |s| (s.generation, s.stack_generation));
        let rest = match &shared.rest {
            Ok(r) => Some(r.clone()),
            Err(e) => {
                warn!("SDF object {entity}: no hull, so it is not drawn: {e}");
                None
            }
        };
        let rebased = shared.rebased.clone();
        let mut state = HullState {
            asset: id,
            hull_detail: settings.hull_detail,
            method: settings.method,
            rest: rest.clone(),
            gpu: None,
            stack: Arc::new(encoded),
            deformation: Arc::new(stack.clone()),
            layered: !stack.layers.is_empty(),
            hull: None,
            hull_rest_box: nlst::math::Aabb::EMPTY,
            hull_stack_generation: stack_generation + 1,
            rebased: rebased.clone(),
            moved_volumes,
            spare_stacks: Vec::new(),
            object_size: sdf.program().size() as f32,
            triangles: 0,
            coarse: false,
            any_pose: None,
            changed_frame: frame,
            generation: generation + 1,
            stack_generation: stack_generation + 1,
            fixed_generation: previous.map_or(0, |s| s.fixed_generation) + 1,
            error: rest.is_none().then(|| "the hull could not be built".to_string()),
            update_ms: 0.0,
        };
        if let Some(rest) = rest {
            if let Err(e) = stack.validate() {
                warn!("SDF object {entity}: invalid deformer, so it is not drawn: {e}");
                state.error = Some(e.to_string());
            } else {
                // Triangles where the deformation bends now; later poses of the
                // same layers keep them (the GPU moves the vertices). Without
                // layers nothing bends: the decimated hull draws the same
                // shape with a fraction of the triangles, and is the same for
                // every object of the shape.
                if stack.layers.is_empty() {
                    // There is one wherever there is a rest hull.
                    if let Some(built) = shared.undeformed(sdf) {
                        state.take_build(entity, built);
                    }
                } else {
                    // Chosen after the loop, with the other objects' whose
                    // layers changed, in parallel.
                    let decimated =
                        DeformedHull::tries_decimated(&stack, ChosenFor::AnyPose).then(|| shared.decimated()).flatten();
                    let program = shared.program(sdf).clone();
                    let prepared_ms = ms_since(object_start);
                    let build =
                        LayeredBuild { entity, state, rest, decimated, settings: hull_settings, program, prepared_ms };
                    // A new object's first build (nothing drawn yet to keep
                    // up with) off the main thread, as a new shape's meshing.
                    if computed.state.is_none() && settings.build_hulls_in_background {
                        first_builds.start(build);
                    } else {
                        layered.push(build);
                    }
                    continue;
                }
            }
        }
        set_culling_bounds(&mut commands, entity, bounds.as_deref_mut(), culling_bounds(&state));
        state.update_ms = ms_since(object_start);
        computed.state = Some(state);
        rebuilt += 1;
    }
    // The layered objects' triangles, 1 to 5 ms each, on Bevy's compute
    // task pool (in this frame: their new layers show in it).
    let chosen: Vec<(DeformedHull, GpuObject, f64)> = if layered.len() > 1 {
        ComputeTaskPool::get().scope(|scope| {
            for build in &layered {
                scope.spawn(async move { build.choose() });
            }
        })
    } else {
        layered.iter().map(LayeredBuild::choose).collect()
    };
    // With the new objects' first builds done off the main thread, unless
    // the object went or took another shape or hull setting meanwhile
    // (then it starts again); each is posed anew in the next frame.
    first_builds.taken.clear();
    let mut restarting = 0;
    let first: Vec<_> = first_builds
        .take_finished()
        .into_iter()
        .filter(|(build, ..)| {
            let Ok((_, shape, hull, computed, ..)) = shapes.get(build.entity) else { return false };
            let same_shape = shape.0.id() == build.state.asset
                && sdfs
                    .get(build.state.asset)
                    .is_some_and(|sdf| hull_settings(&hull, sdf, settings.hull_detail) == build.settings);
            let taken = computed.state.is_none() && same_shape;
            // Not drawn yet, and started again next frame: still waiting.
            restarting += usize::from(!taken && computed.state.is_none());
            taken
        })
        .collect();
    first_builds.taken.extend(first.iter().map(|(build, ..)| build.entity));
    let first_ms: f64 = first.iter().map(|(.., ms)| ms).sum();
    let done = layered.into_iter().zip(chosen).map(|(b, (h, g, ms))| (b, h, g, ms)).chain(first);
    for (build, deformed, gpu, chosen_ms) in done {
        let LayeredBuild { entity, mut state, prepared_ms, .. } = build;
        let Ok((_, _, _, mut computed, _, mut bounds)) = shapes.get_mut(entity) else { continue };
        state.take_build(entity, (Arc::new(deformed), Arc::new(gpu)));
        set_culling_bounds(&mut commands, entity, bounds.as_deref_mut(), culling_bounds(&state));
        state.update_ms = prepared_ms + chosen_ms;
        computed.state = Some(state);
        rebuilt += 1;
    }
    // Settling builds done for objects that have held still since.
    let generations = |e: Entity| {
        let state = shapes.get(e).ok()?.3.state.as_ref()?;
        Some((state.generation, state.stack_generation))
    };
    let (mut settled, mut settle_ms) = (0, 0.0);
    for (entity, built) in settling.take_finished(!settings.build_hulls_in_background, generations) {
        let Ok((_, _, _, mut computed, _, mut bounds)) = shapes.get_mut(entity) else { continue };
        let Some(state) = computed.state.as_mut() else { continue };
        settle_ms += built.ms;
        state.take_settled(entity, *built);
        set_culling_bounds(&mut commands, entity, bounds.as_deref_mut(), culling_bounds(state));
        settled += 1;
    }
    // Hulls whose last object went: dropped, so their memory goes with it.
    shared_hulls.retain_waiting(|e| shapes.contains(e));
    shared_hulls.drop_unused();
    diagnostics.rest_hulls_built = shared_hulls.built;
    diagnostics.shared_hulls = shared_hulls.len();
    diagnostics.shapes_meshing = shared_hulls.building();
    diagnostics.objects_waiting = shared_hulls.waiting() + first_builds.building.len() + restarting;
    diagnostics.hulls_rebuilt = rebuilt;
    diagnostics.stacks_updated = restacked;
    diagnostics.hulls_settled = settled;
    diagnostics.hulls_settling = settling.len();
    diagnostics.background_build_ms = meshed_ms + first_ms + settle_ms;
    diagnostics.hull_update_ms = ms_since(start);
    diagnostics.effector_update_ms = effector_times.kelvinlet + effector_times.warp + effector_times.lattice;
}

/// Warns where a deformation sent some of a hull's triangles out of f32's
/// reach (they are not drawn).
fn warn_dropped(entity: Entity, hull: &DeformedHull) {
    if hull.stats.dropped_triangles > 0 {
        warn!(
            "SDF object {entity}: the deformation sent {} hull triangles beyond ±{:e} (where f32 cannot hold their \
             squares) or to NaN; drawing the rest",
            hull.stats.dropped_triangles,
            nlst::math::MAX_COORDINATE
        );
    }
}

/// Where the object can be, in the shape's space, for Bevy's frustum culling,
/// the shadow views' and whether its start points are worth rasterising
/// (the render world's `estimated_pixels`): without layers the rest hull's box, with them the
/// stack's image of the deformed hull's rest box (its bound holds for every
/// pose the GPU deforms the hull to); `None` where nothing is drawn or the
/// bound is not finite (the object is then not culled).
fn culling_bounds(state: &HullState) -> Option<Aabb> {
    state.gpu.as_ref()?;
    let origin = state.origin();
    if state.deformation.layers.is_empty() {
        return state.rest.as_ref().map(|rest| rest_bounds(rest, origin));
    }
    let image = state.deformation.image_bound(&state.hull_rest_box);
    // f32's rounding of the GPU's deformed hull, on the safe side.
    let image = image.expanded(1e-5 * image.diagonal());
    let (lo, hi) = ((image.min + origin).as_vec3(), (image.max + origin).as_vec3());
    (image.is_bounded() && lo.is_finite() && hi.is_finite()).then(|| Aabb::from_min_max(lo, hi))
}

/// Gives the entity `bounds` (in place where it has an `Aabb`), or takes
/// its `Aabb` away.
fn set_culling_bounds(commands: &mut Commands, entity: Entity, current: Option<&mut Aabb>, bounds: Option<Aabb>) {
    match (current, bounds) {
        (Some(current), Some(bounds)) => {
            if *current != bounds {
                *current = bounds;
            }
        }
        (None, Some(bounds)) => {
            commands.entity(entity).try_insert(bounds);
        }
        (Some(_), None) => {
            commands.entity(entity).try_remove::<Aabb>();
        }
        (None, None) => {}
    }
}

/// The box around a rest hull's vertices, in the shape's space (the rest
/// hull is in the space of `origin`).
fn rest_bounds(rest: &RestHull, origin: DVec3) -> Aabb {
    let (lo, hi) = rest.positions.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), p| {
        let p = (*p + origin).as_vec3();
        (lo.min(p), hi.max(p))
    });
    if lo.cmple(hi).all() { Aabb::from_min_max(lo, hi) } else { Aabb::from_min_max(Vec3::ZERO, Vec3::ZERO) }
}

impl NlstDiagnostics {
    /// The plugin's CPU time per frame, main and render world together, ms.
    pub fn cpu_ms(&self) -> f64 {
        self.skin_update_ms + self.effector_update_ms + self.hull_update_ms + self.render_cpu_ms
    }
}

/// Each effector system's CPU time in the last frame, milliseconds: each
/// writes its own, and the hull update, which runs after them, sums them
/// into [`NlstDiagnostics::effector_update_ms`].
#[derive(Resource, Reflect, Clone, Debug, Default)]
#[reflect(Resource, Default)]
pub struct EffectorTimes {
    /// [`crate::effector::update_effectors`] (Kelvinlet effectors).
    pub kelvinlet: f64,
    /// [`crate::warp_effector::update_warp_effectors`] (twist and bend effectors).
    pub warp: f64,
    /// [`crate::lattice_cage::update_lattice_cages`].
    pub lattice: f64,
}

/// Milliseconds since `start`.
pub(crate) fn ms_since(start: std::time::Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}

/// What the last frame's hull update did, for benchmarks and inspectors.
#[derive(Resource, Reflect, Clone, Debug, Default)]
#[reflect(Resource, Default)]
pub struct NlstDiagnostics {
    /// Hulls whose triangles were chosen anew (shape, detail or layers changed).
    pub hulls_rebuilt: usize,
    /// Of [`Self::hulls_rebuilt`], the rest hulls meshed (the others were
    /// shared: every object of one shape at one [`DeformationHull`] setting
    /// uses the same rest hull, and without layers the same decimated hull).
    pub rest_hulls_built: usize,
    /// Rest hulls held for the objects of the scene: one per shape and hull
    /// setting in use.
    pub shared_hulls: usize,
    /// Shapes new to the scene being meshed on Bevy's async compute task
    /// pool ([`crate::settings::NlstSettings::build_hulls_in_background`]).
    pub shapes_meshing: usize,
    /// Objects waiting for their shape's hulls ([`Self::shapes_meshing`]) or,
    /// new with layers, for their first triangles (both built on Bevy's
    /// async compute task pool): not drawn yet, or drawn as they were before
    /// their shape or hull settings changed.
    pub objects_waiting: usize,
    /// Objects whose deformer parameters were re-encoded (a new pose).
    pub stacks_updated: usize,
    /// Settled objects whose triangles chosen for the pose they hold were
    /// swapped in (built off the main thread, [`crate::SETTLE_FRAMES`]).
    pub hulls_settled: usize,
    /// Settled objects whose triangles are still being chosen on Bevy's
    /// async compute task pool (they draw with those they moved with).
    pub hulls_settling: usize,
    /// CPU time, on Bevy's async compute task pool, of the builds taken in
    /// this frame (shapes meshed, new objects' first triangles,
    /// [`Self::hulls_settled`]), milliseconds:
    /// not the main world's, so not in [`Self::cpu_ms`].
    pub background_build_ms: f64,
    /// CPU time of the hull update system, milliseconds.
    pub hull_update_ms: f64,
    /// CPU time of posing the [`crate::skin::SdfSkin`] layers, milliseconds.
    pub skin_update_ms: f64,
    /// CPU time of the effector systems (Kelvinlet, twist and bend
    /// effectors, lattice cages) writing their layers, milliseconds.
    pub effector_update_ms: f64,
    /// CPU time of the plugin's render-world systems in the last rendered
    /// frame (extraction, buffers, hull-update and trace commands), milliseconds.
    pub render_cpu_ms: f64,
    /// Object traces in the last rendered frame: each object once per view
    /// that sees it (its render layers, its bounds in the view's frustum).
    pub traces: usize,
    /// Of [`Self::traces`], those that ran the
    /// tracer generated for their SDF program (the rest ran the interpreter,
    /// see [`crate::settings::NlstSettings::specialise_programs`]).
    pub specialised_traces: usize,
    /// Of [`Self::traces`], those whose start points came from the deformed
    /// hull rasterised from the camera (the rest walked its BVH per pixel or,
    /// without deformer layers, needed no start points; see
    /// [`crate::settings::NlstSettings::rasterise_starts`]).
    pub rasterised_traces: usize,
    /// Object traces into shadow maps in the last rendered frame: each object
    /// that casts shadows once per shadow view (a directional light's cascade,
    /// a point light's cube face, a spot light) whose render layers it shares.
    pub shadow_traces: usize,
    /// GPU buffers the plugin held in the last rendered frame (each object's
    /// five, a deformed object's previous stack, a settled object's also
    /// those of the triangles it moved with,
    /// each camera's and shadow view's, the shadow views' shared
    /// per-pixel outputs, the shared bounds): steady while the scene is, so a
    /// leak shows here.
    pub gpu_buffers: usize,
    /// Bytes of [`Self::gpu_buffers`].
    pub gpu_bytes: u64,
    /// Bytes the plugin wrote into its GPU buffers in the last rendered
    /// frame (through its staging belt: new poses and parameters, per-view
    /// data, whole stacks where a weight volume is new; a new object's
    /// buffers are made with their contents and not counted): what a frame
    /// costs in uploads.
    pub uploaded_bytes: u64,
    /// Bind groups of the views (cameras and shadow views) the plugin made
    /// in the last rendered frame: none while the views and the buffers they
    /// bind stay (a new view, a resized one, a view's first rasterised
    /// object or first motion vectors make some). An object's own are made
    /// with its buffers and not counted.
    pub bind_groups_made: usize,
    /// Render pipelines still compiling in the last rendered frame (the
    /// render world's, Bevy's among them): until none are, an object may
    /// draw with the interpreter or not yet at all, and each compilation
    /// (seconds on a software driver) takes CPU from the frames it overlaps.
    pub pipelines_compiling: usize,
    /// Times the program arena's buffers have been made since the renderer
    /// started (the shapes drawn without layers share one set of buffers
    /// of their programs, docs/design.md "Shared hulls"): a shape that joins
    /// or leaves is written in place, so this grows with each doubling of
    /// the shapes drawn, not with each new shape.
    pub program_arena_builds: u64,
}

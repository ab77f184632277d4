//! The hulls that depend on a shape alone, built once per shape and shared
//! by every object drawn with it: the rest hull (the meshed offset surface)
//! for every object, and for objects without deformer layers also their
//! decimated hull and its GPU encoding. A thousand props of one asset then
//! mesh it once, not a thousand times (docs/design.md, "Shared hulls").
//!
//! A shape new to the scene is meshed on Bevy's async compute task pool
//! (its rest hull, its decimated hull, and its undeformed hull and encoding
//! where an object without layers asked): a few milliseconds a shape that a
//! level streaming in its props would otherwise take from its frames. Its
//! objects are drawn once it is done, a frame or a few later, as a mesh is
//! drawn once its asset has loaded.

use std::collections::{HashMap, HashSet};
use std::sync::Arc;

use bevy::prelude::*;
use bevy::tasks::{AsyncComputeTaskPool, Task, block_on, futures::check_ready};
use nlst::deform::DeformStack;
use nlst::glam::DVec3;
use nlst::gpu::GpuObject;
use nlst::hull::{DeformedHull, HullSettings, RestHull};
use nlst::sdf::SdfProgram;

use crate::asset::Sdf;

/// A shape's hulls at one set of hull settings.
pub(crate) struct SharedHull {
    settings: HullSettings,
    /// Where the shape lies far from its own origin: the origin it is traced
    /// from and its program there (docs/design.md, "Rebased objects").
    pub(crate) rebased: Option<(DVec3, Arc<SdfProgram>)>,
    /// The rest hull, or why it could not be built.
    pub(crate) rest: Result<Arc<RestHull>, String>,
    /// The decimated rest hull, built with the rest hull (none where that
    /// could not be built).
    decimated: Option<Arc<RestHull>>,
    /// Without layers: the decimated hull and its encoding, on first use.
    undeformed: Option<(Arc<DeformedHull>, Arc<GpuObject>)>,
}

impl SharedHull {
    /// `sdf`'s hulls at `settings`: its rest hull meshed (rebased where the
    /// shape lies far from its own origin) and decimated, and where
    /// `undeformed`, the hull and encoding of the shape without layers.
    fn build(sdf: &SdfProgram, settings: &HullSettings, undeformed: bool) -> SharedHull {
        let rebased = sdf.rebase_origin().map(|o| (o, Arc::new(sdf.rebased(o))));
        let program = rebased.as_ref().map_or(sdf, |(_, p)| &**p);
        let rest = RestHull::build(program, settings).map(Arc::new).map_err(|e| e.to_string());
        let decimated = rest.as_ref().ok().map(|r| Arc::new(r.simplified(program, settings)));
        let undeformed = decimated.as_ref().filter(|_| undeformed).map(|d| undeformed_hull(d, settings, program));
        SharedHull { settings: settings.clone(), rebased, rest, decimated, undeformed }
    }

    /// The program the hulls are built from: the rebased one where there is one.
    pub(crate) fn program<'a>(&'a self, sdf: &'a Sdf) -> &'a SdfProgram {
        self.rebased.as_ref().map_or(sdf.program(), |(_, p)| &**p)
    }

    /// The rest hull decimated (`RestHull::simplified`), where there is a
    /// rest hull.
    pub(crate) fn decimated(&self) -> Option<Arc<RestHull>> {
        self.decimated.clone()
    }

    /// The hull and encoding of the shape drawn without layers: its
    /// decimated rest hull, nothing bends; built the first time an object
    /// asks where the shape's first build was for objects with layers.
    /// `None` where there is no rest hull.
    pub(crate) fn undeformed(&mut self, sdf: &Sdf) -> Option<(Arc<DeformedHull>, Arc<GpuObject>)> {
        if self.undeformed.is_none() {
            let decimated = self.decimated.as_ref()?;
            self.undeformed = Some(undeformed_hull(decimated, &self.settings, self.program(sdf)));
        }
        self.undeformed.clone()
    }
}

/// `decimated` drawn without layers (nothing bends) and its encoding with
/// `program`, the one the hulls are built from.
fn undeformed_hull(
    decimated: &RestHull,
    settings: &HullSettings,
    program: &SdfProgram,
) -> (Arc<DeformedHull>, Arc<GpuObject>) {
    let stack = DeformStack::default();
    let hull = DeformedHull::new(decimated, &stack, settings);
    let gpu = Arc::new(GpuObject::encode(program, &stack, &hull));
    (Arc::new(hull), gpu)
}

/// A shape's hulls being built on the async compute task pool.
struct Building {
    settings: HullSettings,
    /// The hulls, and the CPU time they took, ms.
    task: Task<(SharedHull, f64)>,
}

/// Every shape's shared hulls, by asset and hull settings.
#[derive(Resource, Default)]
pub(crate) struct SharedHulls {
    shapes: HashMap<AssetId<Sdf>, Vec<SharedHull>>,
    /// The hulls being built, by asset and hull settings.
    building: HashMap<AssetId<Sdf>, Vec<Building>>,
    /// Objects whose shape's hulls are being built: drawn as they were (or
    /// not yet) until they are done.
    waiting: HashSet<Entity>,
    /// Rest hulls meshed in the current frame.
    pub(crate) built: usize,
}

impl SharedHulls {
    /// The hulls of `sdf` (asset `id`) at `settings` for object `entity`:
    /// `None` while they are being built off the main thread (the object
    /// waits, and asks again each frame until they are done). A shape no
    /// object has yet is meshed there where `background`, else in this
    /// call; `undeformed`: the object has no layers, so the build also
    /// makes the shape's undeformed hull and encoding.
    pub(crate) fn get(
        &mut self,
        entity: Entity,
        id: AssetId<Sdf>,
        sdf: &Sdf,
        settings: &HullSettings,
        background: bool,
        undeformed: bool,
    ) -> Option<&mut SharedHull> {
        let building = self.building.get(&id).and_then(|builds| builds.iter().position(|b| b.settings == *settings));
        let found = self.shapes.get(&id).and_then(|hulls| hulls.iter().position(|h| h.settings == *settings));
        let index = match (found, building) {
            (Some(index), _) => index,
            (None, Some(_)) if background => {
                self.waiting.insert(entity);
                return None;
            }
            // Needed now: the build under way is waited for.
            (None, Some(at)) => {
                let builds = self.building.get_mut(&id).expect("a build of the shape");
                let (hull, _) = block_on(builds.swap_remove(at).task);
                if builds.is_empty() {
                    self.building.remove(&id);
                }
                self.keep(id, hull)
            }
            (None, None) if background => {
                let (program, for_task) = (sdf.program().clone(), settings.clone());
                let task = AsyncComputeTaskPool::get().spawn(async move {
                    let start = std::time::Instant::now();
                    let hull = SharedHull::build(&program, &for_task, undeformed);
                    (hull, start.elapsed().as_secs_f64() * 1e3)
                });
                self.building.entry(id).or_default().push(Building { settings: settings.clone(), task });
                self.waiting.insert(entity);
                return None;
            }
            (None, None) => {
                let hull = SharedHull::build(sdf.program(), settings, undeformed);
                self.keep(id, hull)
            }
        };
        self.waiting.remove(&entity);
        self.shapes.get_mut(&id).map(|hulls| &mut hulls[index])
    }

    /// Keeps `hull`, built for shape `id`: its index among the shape's.
    fn keep(&mut self, id: AssetId<Sdf>, hull: SharedHull) -> usize {
        self.built += 1;
        let hulls = self.shapes.entry(id).or_default();
        hulls.push(hull);
        hulls.len() - 1
    }

    /// Keeps the hulls built off the main thread that are done (the objects
    /// that wait for them ask again this frame): the CPU time they took on
    /// the pool, ms.
    pub(crate) fn take_finished(&mut self) -> f64 {
        let mut done = Vec::new();
        self.building.retain(|&id, builds| {
            builds.retain_mut(|b| match b.task.is_finished().then(|| check_ready(&mut b.task)).flatten() {
                Some(built) => {
                    done.push((id, built));
                    false
                }
                None => true,
            });
            !builds.is_empty()
        });
        let mut ms = 0.0;
        for (id, (hull, took)) in done {
            self.keep(id, hull);
            ms += took;
        }
        ms
    }

    /// Whether `entity` waits for its shape's hulls.
    pub(crate) fn is_waiting(&self, entity: Entity) -> bool {
        !self.waiting.is_empty() && self.waiting.contains(&entity)
    }

    /// Stops waiting for the objects that went.
    pub(crate) fn retain_waiting(&mut self, mut keep: impl FnMut(Entity) -> bool) {
        if !self.waiting.is_empty() {
            self.waiting.retain(|&e| keep(e));
        }
    }

    /// Objects waiting for their shape's hulls.
    pub(crate) fn waiting(&self) -> usize {
        self.waiting.len()
    }

    /// Shapes whose hulls are being built.
    pub(crate) fn building(&self) -> usize {
        self.building.values().map(Vec::len).sum()
    }

    /// The hulls of `id` at `settings`, where some object has them.
    pub(crate) fn find(&mut self, id: AssetId<Sdf>, settings: &HullSettings) -> Option<&mut SharedHull> {
        self.shapes.get_mut(&id)?.iter_mut().find(|h| h.settings == *settings)
    }

    /// Forgets a shape's hulls (its asset changed or went away), and drops
    /// their builds under way: objects that still hold them keep them until
    /// they rebuild. Whether some were built (objects drew the shape).
    pub(crate) fn forget(&mut self, id: AssetId<Sdf>) -> bool {
        self.building.remove(&id);
        self.shapes.remove(&id).is_some()
    }

    /// Drops the hulls no object holds any more (the cache holds the only
    /// reference to their rest hull; every object that uses a shared hull
    /// holds its rest hull).
    pub(crate) fn drop_unused(&mut self) {
        self.shapes.retain(|_, hulls| {
            hulls.retain(|h| h.rest.as_ref().is_ok_and(|r| Arc::strong_count(r) > 1));
            !hulls.is_empty()
        });
    }

    /// Shapes and settings with hulls held, for diagnostics.
    pub(crate) fn len(&self) -> usize {
        self.shapes.values().map(Vec::len).sum()
    }
}

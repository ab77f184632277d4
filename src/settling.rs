//! Settling in the background. A deformed object that has held still for
//! [`crate::SETTLE_FRAMES`] gets triangles chosen again for the pose it
//! holds (fewer to rasterise and walk). That choice costs 1 to 5 ms of CPU
//! an object, and objects tend to stop together (a crowd halting, a brush
//! let go), so it runs on Bevy's async compute task pool while the object
//! goes on drawing with the triangles it moved with. The hull update swaps
//! the new ones in when they are done, unless the object has moved or been
//! rebuilt since, which drops the task (docs/design.md, "Settled objects").
//! Without [`crate::settings::NlstSettings::build_hulls_in_background`] the
//! build is waited for in the frame it starts.

use std::collections::HashMap;
use std::sync::Arc;

use bevy::prelude::*;
use bevy::tasks::{AsyncComputeTaskPool, Task, block_on, futures::check_ready};
use nlst::deform::DeformStack;
use nlst::gpu::GpuObject;
use nlst::hull::{ChosenFor, DeformedHull, HullSettings, RestHull};
use nlst::sdf::SdfProgram;

/// Triangles chosen for one held pose, off the main thread.
pub(crate) struct SettledBuild {
    pub(crate) hull: DeformedHull,
    pub(crate) gpu: GpuObject,
    /// CPU time of the build, on the pool's thread, ms.
    pub(crate) ms: f64,
}

/// An object's settling build under way, with what it was started from.
struct Settling {
    /// The object's hull and stack generations when it started: a build of
    /// another hull or pose is dropped.
    generation: u64,
    stack_generation: u64,
    task: Task<SettledBuild>,
}

/// Settled builds swapped in per frame, at most: each is a new upload of the
/// object's hull in the render world (40 to 70 µs of CPU on lavapipe), and
/// a crowd that stops together would pay them all in one frame.
pub(crate) const SWAPS_PER_FRAME: usize = 16;

/// A finished build, with its object.
pub(crate) type Settled = (Entity, Box<SettledBuild>);

/// The settling builds under way, by entity.
#[derive(Resource, Default)]
pub(crate) struct SettlingHulls(HashMap<Entity, Settling>);

impl SettlingHulls {
    /// Whether `entity` has a build under way.
    pub(crate) fn contains(&self, entity: Entity) -> bool {
        self.0.contains_key(&entity)
    }

    /// Builds under way.
    pub(crate) fn len(&self) -> usize {
        self.0.len()
    }

    /// Starts choosing `entity`'s triangles for the pose `stack` holds, on
    /// `rest` or, where its deformation allows, on the shape's `decimated`
    /// rest hull; encoded with `program`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn start(
        &mut self,
        entity: Entity,
        (generation, stack_generation): (u64, u64),
        settings: HullSettings,
        program: SdfProgram,
        rest: Arc<RestHull>,
        decimated: Option<Arc<RestHull>>,
        stack: Arc<DeformStack>,
    ) {
        let task = AsyncComputeTaskPool::get().spawn(async move {
            let start = std::time::Instant::now();
            let decimated = decimated.filter(|_| DeformedHull::tries_decimated(&stack, ChosenFor::ThisPose));
            let hull = DeformedHull::on_fewest(&rest, decimated.as_deref(), &stack, &settings, ChosenFor::ThisPose);
            let gpu = GpuObject::encode(&program, &stack, &hull);
            SettledBuild { hull, gpu, ms: start.elapsed().as_secs_f64() * 1e3 }
        });
        self.0.insert(entity, Settling { generation, stack_generation, task });
    }

    /// The builds that have finished (at most [`SWAPS_PER_FRAME`]; all of
    /// them, waited for, where `wait`) for objects whose hull and stack
    /// `generations` are still those they started from. The builds of
    /// objects that moved, were rebuilt or went (`None`) are dropped, which
    /// cancels them.
    pub(crate) fn take_finished(
        &mut self,
        wait: bool,
        mut generations: impl FnMut(Entity) -> Option<(u64, u64)>,
    ) -> Vec<Settled> {
        let mut done = Vec::new();
        self.0.retain(|&entity, s| {
            if generations(entity) != Some((s.generation, s.stack_generation)) {
                return false;
            }
            if wait {
                done.push((entity, Box::new(block_on(&mut s.task))));
                return false;
            }
            // The rest wait for a later frame: each swap is an upload.
            if done.len() >= SWAPS_PER_FRAME || !s.task.is_finished() {
                return true;
            }
            match check_ready(&mut s.task) {
                Some(built) => {
                    done.push((entity, Box::new(built)));
                    false
                }
                None => true,
            }
        });
        done
    }
}

//! Per-object GPU figures for inspectors, while
//! [`crate::settings::NlstSettings::object_stats`]: after a camera view's
//! traces, one pass over each object's rectangle counts what its pixels cost
//! (`object_stats.wgsl`, from the per-pixel outcome and work counts the
//! tracer writes anyway); the counts are copied to a staging buffer, mapped
//! once the frame is submitted, and summed over the views into each main
//! world entity's [`NlstObjectStats`] a frame or two later.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use bevy::prelude::*;
use bevy::render::render_resource::{BindGroup, Buffer, MapMode};

use crate::components::SdfShape;

/// Counters per view entry, as `object_stats.wgsl` writes them.
pub const OBJECT_STATS_WORDS: usize = 5;

/// What one SDF object's pixels cost on the GPU in the last frame read back,
/// over every camera view that traced it (added while
/// [`crate::settings::NlstSettings::object_stats`] is on; zero where no view
/// traced it). Pixels held by a nearer object count for that one.
#[derive(Component, Reflect, Clone, Copy, Debug, Default, PartialEq)]
#[reflect(Component, Default, Debug, PartialEq)]
pub struct NlstObjectStats {
    /// Pixels the object holds in the image: its hits, and misses in its
    /// screen rectangle that no other object took.
    pub pixels: u64,
    /// Of those, its surface's pixels.
    pub hit_pixels: u64,
    /// SDF evaluations the trace spent on those pixels.
    pub sdf_evaluations: u64,
    /// Jacobian evaluations (deformer calls with `J`) spent on them.
    pub jacobian_evaluations: u64,
    /// Pixels whose ray met a fold-over (`det J` at or below the setting).
    pub fold_over_pixels: u64,
    /// GPU time of its traces (their compute passes, timestamped; the raster
    /// of its start points not included), ms; 0 where the device has no
    /// timestamp queries.
    pub gpu_ms: f64,
}

impl NlstObjectStats {
    fn add(&mut self, words: &[u32]) {
        self.pixels += u64::from(words[0]);
        self.hit_pixels += u64::from(words[1]);
        self.sdf_evaluations += u64::from(words[2]);
        self.jacobian_evaluations += u64::from(words[3]);
        self.fold_over_pixels += u64::from(words[4]);
    }
}

/// A camera view's counting this frame: where the pass counts, where the
/// counts are copied, and which main-world entity each entry is.
pub(crate) struct ViewObjectStats {
    pub counts: Buffer,
    /// The counts, then (where timed) each entry's start and end timestamps.
    pub staging: Buffer,
    pub bind_group: BindGroup,
    pub entities: Vec<Entity>,
    /// Where the device has timestamp queries: two per entry, and where they
    /// are resolved.
    pub times: Option<(wgpu::QuerySet, Buffer)>,
    /// Nanoseconds per timestamp tick.
    pub period_ns: f32,
}

/// Shared by both worlds: per main-world entity, the render frame its figures
/// are from and their sum over that frame's views.
#[derive(Resource, Clone, Default)]
pub(crate) struct ObjectStatsShared(Arc<Mutex<ReadBack>>);

#[derive(Default)]
pub(crate) struct ReadBack {
    /// The newest render frame read back.
    newest: u64,
    by_entity: HashMap<Entity, (u64, NlstObjectStats)>,
}

/// Render world: the staging buffers filled this frame, to map once submitted.
#[derive(Resource, Default)]
pub(crate) struct PendingObjectStats {
    frame: u64,
    staging: Mutex<Vec<(Buffer, Vec<Entity>, f32)>>,
}

impl PendingObjectStats {
    /// Queues a view's staging buffer, encoded this frame.
    pub fn push(&self, staging: Buffer, entities: Vec<Entity>, period_ns: f32) {
        self.staging.lock().unwrap_or_else(|e| e.into_inner()).push((staging, entities, period_ns));
    }
}

/// Render world, after the frame's submission: maps this frame's staging
/// buffers; each, once mapped, adds its counts to the shared figures.
pub(crate) fn map_object_stats(mut pending: ResMut<PendingObjectStats>, shared: Res<ObjectStatsShared>) {
    pending.frame += 1;
    let frame = pending.frame;
    let queued: Vec<_> = pending.staging.get_mut().unwrap_or_else(|e| e.into_inner()).drain(..).collect();
    for (staging, entities, period_ns) in queued {
        let shared = shared.0.clone();
        let buffer = staging.clone();
        staging.slice(..).map_async(MapMode::Read, move |mapped| {
            if mapped.is_err() {
                return;
            }
            let words: Vec<u32> = buffer
                .slice(..)
                .get_mapped_range()
                .chunks_exact(4)
                .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            buffer.unmap();
            let mut read = shared.lock().unwrap_or_else(|e| e.into_inner());
            read.newest = read.newest.max(frame);
            let (counts, times) = words.split_at((entities.len() * OBJECT_STATS_WORDS).min(words.len()));
            for (k, (entity, counts)) in entities.iter().zip(counts.chunks_exact(OBJECT_STATS_WORDS)).enumerate() {
                let slot = read.by_entity.entry(*entity).or_insert((frame, NlstObjectStats::default()));
                if slot.0 != frame {
                    *slot = (frame, NlstObjectStats::default());
                }
                slot.1.add(counts);
                // Two u64 timestamps per entry, as four words.
                if let Some(t) = times.get(4 * k..4 * k + 4) {
                    let at = |lo: u32, hi: u32| u64::from(lo) | (u64::from(hi) << 32);
                    let ticks = at(t[2], t[3]).saturating_sub(at(t[0], t[1]));
                    slot.1.gpu_ms += ticks as f64 * f64::from(period_ns) * 1e-6;
                }
            }
        });
    }
}

/// Main world: the figures read back into each SDF object's
/// [`NlstObjectStats`] (zero for objects no view traced in that frame).
pub(crate) fn read_object_stats(
    shared: Res<ObjectStatsShared>,
    settings: Res<crate::settings::NlstSettings>,
    mut commands: Commands,
    mut shapes: Query<(Entity, Option<&mut NlstObjectStats>), With<SdfShape>>,
) {
    if !settings.object_stats {
        return;
    }
    let mut read = shared.0.lock().unwrap_or_else(|e| e.into_inner());
    let newest = read.newest;
    read.by_entity.retain(|_, (frame, _)| *frame + 8 > newest);
    for (entity, stats) in &mut shapes {
        let now = read.by_entity.get(&entity).filter(|(frame, _)| *frame == newest).map_or_else(default, |s| s.1);
        match stats {
            Some(mut stats) => {
                stats.set_if_neq(now);
            }
            None => {
                commands.entity(entity).insert(now);
            }
        }
    }
}

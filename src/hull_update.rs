//! Main world, each frame: gather each shape's deformer stack (its transform as
//! the last layer), and rebuild its hull and GPU encoding only when an input
//! changed.

use std::collections::HashSet;
use std::sync::Arc;

use bevy::prelude::*;
use nlst::deform::{DeformStack, Deformer};
use nlst::gpu::GpuObject;
use nlst::hull::{DeformedHull, HullSettings, RestHull};
use nlst::math::Aabb;

use crate::asset::Sdf;
use crate::components::{DeformationHull, SdfDeformer, SdfShape, ShapeDeformers};
use crate::settings::{NlstMethod, NlstSettings};

/// What the last build of a hull used and produced.
#[derive(Clone, Debug)]
pub(crate) struct HullState {
    asset: AssetId<Sdf>,
    detail: (u32, u32, u32, u32),
    rest: Option<Arc<RestHull>>,
    stack: DeformStack,
    /// The encoded object; `None` when it could not be built.
    pub(crate) gpu: Option<Arc<GpuObject>>,
    /// World bounds of the deformed hull.
    pub(crate) bounds: Aabb,
    /// Rest-space size of the shape (its bounds diagonal).
    pub(crate) object_size: f32,
    pub(crate) triangles: usize,
    pub(crate) generation: u64,
    pub(crate) error: Option<String>,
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

/// The shape's layers in order (none for [`NlstMethod::Undeformed`]), then its transform.
fn gather_stack(
    transform: &GlobalTransform,
    layers: Option<&ShapeDeformers>,
    deformers: &Query<&SdfDeformer>,
    method: NlstMethod,
) -> DeformStack {
    let mut found: Vec<(i32, Entity, Deformer)> = layers
        .filter(|_| method != NlstMethod::Undeformed)
        .map(|l| {
            l.entities()
                .iter()
                .filter_map(|&e| deformers.get(e).ok().map(|d| (d.order, e, d.deformer.clone())))
                .collect()
        })
        .unwrap_or_default();
    found.sort_by_key(|(order, e, _)| (*order, *e));
    let mut stack: Vec<Deformer> = found.into_iter().map(|(_, _, d)| d).collect();
    let a = transform.affine();
    stack.push(Deformer::Affine(nlst::glam::DAffine3::from_cols_array(&a.to_cols_array().map(|v| v as f64))));
    DeformStack::new(stack)
}

/// Rebuilds hulls whose shape, detail, deformers or transform changed.
pub fn update_hulls(
    sdfs: Res<Assets<Sdf>>,
    mut asset_events: MessageReader<AssetEvent<Sdf>>,
    mut shapes: Query<(Entity, &SdfShape, &mut DeformationHull, &GlobalTransform, Option<&ShapeDeformers>)>,
    deformers: Query<&SdfDeformer>,
    settings: Res<NlstSettings>,
    mut diagnostics: ResMut<NlstDiagnostics>,
) {
    let start = std::time::Instant::now();
    let mut rebuilt = 0;
    let modified: HashSet<AssetId<Sdf>> = asset_events
        .read()
        .filter_map(|e| match e {
            AssetEvent::Modified { id } | AssetEvent::LoadedWithDependencies { id } => Some(*id),
            _ => None,
        })
        .collect();
    for (entity, shape, mut hull, transform, layers) in &mut shapes {
        let Some(sdf) = sdfs.get(&shape.0) else { continue };
        let id = shape.0.id();
        let detail = (hull.cells, hull.max_levels, hull.error_fraction.to_bits(), settings.hull_detail.to_bits());
        let stack = gather_stack(transform, layers, &deformers, settings.method);
        let previous = hull.state.as_ref();
        let rest_stale = previous.is_none_or(|s| s.asset != id || s.detail != detail || modified.contains(&id));
        if !rest_stale && previous.is_some_and(|s| s.stack == stack) {
            continue;
        }
        let hull_settings = hull_settings(&hull, sdf, settings.hull_detail);
        let generation = previous.map_or(0, |s| s.generation) + 1;
        let rest = if rest_stale {
            match RestHull::build(sdf.program(), &hull_settings) {
                Ok(r) => Some(Arc::new(r)),
                Err(e) => {
                    warn!("SDF object {entity}: no hull, so it is not drawn: {e}");
                    None
                }
            }
        } else {
            previous.and_then(|s| s.rest.clone())
        };
        let mut state = HullState {
            asset: id,
            detail,
            rest: rest.clone(),
            stack: stack.clone(),
            gpu: None,
            bounds: Aabb::EMPTY,
            object_size: sdf.program().size() as f32,
            triangles: 0,
            generation,
            error: rest.is_none().then(|| "the hull could not be built".to_string()),
        };
        if let Some(rest) = rest {
            if let Err(e) = stack.validate() {
                warn!("SDF object {entity}: invalid deformer, so it is not drawn: {e}");
                state.error = Some(e.to_string());
            } else {
                let deformed = DeformedHull::new(&rest, &stack, &hull_settings);
                if deformed.stats.dropped_triangles > 0 {
                    warn!(
                        "SDF object {entity}: the deformation sent {} hull triangles to infinity; drawing the rest",
                        deformed.stats.dropped_triangles
                    );
                }
                state.bounds = deformed.bounds();
                state.triangles = deformed.triangles.len();
                state.gpu = Some(Arc::new(GpuObject::encode(sdf.program(), &stack, &deformed)));
            }
        }
        hull.state = Some(state);
        rebuilt += 1;
    }
    diagnostics.hulls_rebuilt = rebuilt;
    diagnostics.hull_update_ms = start.elapsed().as_secs_f64() * 1e3;
}

/// What the last frame's hull update did, for benchmarks and inspectors.
#[derive(Resource, Reflect, Clone, Debug, Default)]
#[reflect(Resource, Default)]
pub struct NlstDiagnostics {
    /// Hulls rebuilt (inputs changed).
    pub hulls_rebuilt: usize,
    /// CPU time of the hull update system, milliseconds.
    pub hull_update_ms: f64,
    /// CPU time of posing the [`crate::skin::SdfSkin`] layers, milliseconds.
    pub skin_update_ms: f64,
}

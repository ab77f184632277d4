//! The hulls that depend on a shape alone, built once per shape and shared
//! by every object drawn with it: the rest hull (the meshed offset surface)
//! for every object, and for objects without deformer layers also their
//! decimated hull and its GPU encoding. A thousand props of one asset then
//! mesh it once, not a thousand times (docs/design.md, "Shared hulls").

use std::collections::HashMap;
use std::sync::Arc;

use bevy::prelude::*;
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
    /// The decimated rest hull, on first use.
    decimated: Option<Arc<RestHull>>,
    /// Without layers: the decimated hull and its encoding, on first use.
    undeformed: Option<(Arc<DeformedHull>, Arc<GpuObject>)>,
}

impl SharedHull {
    /// The program the hulls are built from: the rebased one where there is one.
    pub(crate) fn program<'a>(&'a self, sdf: &'a Sdf) -> &'a SdfProgram {
        self.rebased.as_ref().map_or(sdf.program(), |(_, p)| &**p)
    }

    /// `rest` (this shape's rest hull) decimated (`RestHull::simplified`),
    /// built the first time an object asks.
    pub(crate) fn decimated(&mut self, sdf: &Sdf, rest: &RestHull) -> Arc<RestHull> {
        if let Some(built) = &self.decimated {
            return built.clone();
        }
        let built = Arc::new(rest.simplified(self.program(sdf), &self.settings));
        self.decimated = Some(built.clone());
        built
    }

    /// The decimated rest hull, where an object has had it built.
    pub(crate) fn decimated_if_built(&self) -> Option<Arc<RestHull>> {
        self.decimated.clone()
    }

    /// Keeps `built` as the decimated rest hull unless one is kept already
    /// (built elsewhere, off the main thread: `crate::settling`).
    pub(crate) fn keep_decimated(&mut self, built: Arc<RestHull>) {
        self.decimated.get_or_insert(built);
    }

    /// The hull and encoding of the shape drawn without layers: `rest` (this
    /// shape's rest hull) decimated, nothing bends; built the first time an
    /// object asks.
    pub(crate) fn undeformed(&mut self, sdf: &Sdf, rest: &RestHull) -> (Arc<DeformedHull>, Arc<GpuObject>) {
        if let Some(built) = &self.undeformed {
            return built.clone();
        }
        let decimated = self.decimated(sdf, rest);
        let program = self.program(sdf);
        let stack = DeformStack::default();
        let hull = DeformedHull::new(&decimated, &stack, &self.settings);
        let gpu = Arc::new(GpuObject::encode(program, &stack, &hull));
        let built = (Arc::new(hull), gpu);
        self.undeformed = Some(built.clone());
        built
    }
}

/// Every shape's shared hulls, by asset and hull settings.
#[derive(Resource, Default)]
pub(crate) struct SharedHulls {
    shapes: HashMap<AssetId<Sdf>, Vec<SharedHull>>,
    /// Rest hulls meshed in the current frame.
    pub(crate) built: usize,
}

impl SharedHulls {
    /// The hulls of `sdf` (asset `id`) at `settings`, meshed if no object has
    /// them yet.
    pub(crate) fn get(&mut self, id: AssetId<Sdf>, sdf: &Sdf, settings: &HullSettings) -> &mut SharedHull {
        let hulls = self.shapes.entry(id).or_default();
        let found = hulls.iter().position(|h| h.settings == *settings);
        let index = match found {
            Some(index) => index,
            None => {
                let rebased = sdf.program().rebase_origin().map(|o| (o, Arc::new(sdf.program().rebased(o))));
                let mut hull = SharedHull {
                    settings: settings.clone(),
                    rebased,
                    rest: Err(String::new()),
                    decimated: None,
                    undeformed: None,
                };
                hull.rest = RestHull::build(hull.program(sdf), settings).map(Arc::new).map_err(|e| e.to_string());
                self.built += 1;
                hulls.push(hull);
                hulls.len() - 1
            }
        };
        &mut hulls[index]
    }

    /// The hulls of `id` at `settings`, where some object has them.
    pub(crate) fn find(&mut self, id: AssetId<Sdf>, settings: &HullSettings) -> Option<&mut SharedHull> {
        self.shapes.get_mut(&id)?.iter_mut().find(|h| h.settings == *settings)
    }

    /// Forgets a shape's hulls (its asset changed or went away): objects
    /// that still hold them keep them until they rebuild.
    pub(crate) fn forget(&mut self, id: AssetId<Sdf>) {
        self.shapes.remove(&id);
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

//! Gameplay queries against the deformed shapes, on the CPU: the nearest
//! hit along a ray (the core's NLST, the same method and settings as the
//! image, so a hit lands where the picture shows the surface), and whether
//! a point lies inside a shape (Newton inversion of the deformation, then
//! the rest SDF's sign). Every query reads the hull of the shape's current
//! pose, re-deformed on the CPU on first use after the pose changes and
//! kept until it changes again (docs/design.md, "Queries and picking").

use std::collections::HashMap;
use std::sync::Arc;

use bevy::ecs::system::SystemParam;
use bevy::prelude::*;
use nlst::deform::{InverseSettings, invert_along};
use nlst::glam::DAffine3;
use nlst::hull::DeformedHull;
use nlst::trace::{Method, Outcome, Placement, Ray, TraceTarget, trace_placed};

use crate::asset::Sdf;
use crate::components::{ComputedSdfHull, SdfShape};
use crate::hull_update::HullState;
use crate::settings::NlstSettings;

/// Where a ray met a shape, world space.
#[derive(Clone, Copy, Debug, PartialEq, Reflect)]
pub struct SdfRayHit {
    /// The hit point.
    pub point: Vec3,
    /// The unit surface normal there (outward).
    pub normal: Vec3,
    /// From the ray's origin to the hit, in world units.
    pub distance: f32,
}

/// How [`SdfRayCast::cast_ray`] looks.
pub struct SdfRayCastSettings<'a> {
    /// The angle one result may be off by, seen from the ray's origin
    /// (radians): the hit test's tolerance grows with the distance as a
    /// pixel's footprint does. A camera's pixel angle gives the image's
    /// accuracy.
    pub angular_tolerance: f32,
    /// Hits beyond this distance are ignored.
    pub max_distance: f32,
    /// Only shapes this returns `true` for are tested.
    pub filter: &'a dyn Fn(Entity) -> bool,
    /// Hidden shapes are skipped unless this is `true`.
    pub include_hidden: bool,
}

impl Default for SdfRayCastSettings<'_> {
    fn default() -> Self {
        SdfRayCastSettings {
            angular_tolerance: 1e-3,
            max_distance: f32::INFINITY,
            filter: &|_| true,
            include_hidden: false,
        }
    }
}

/// Each queried shape's hull in its current pose, by entity: (hull
/// generation, stack generation, hull). One for the app, so ray casts,
/// picking and gizmos re-deform a pose once between them.
#[derive(Resource, Default)]
pub struct PosedHulls(HashMap<Entity, (u64, u64, Arc<DeformedHull>)>);

impl PosedHulls {
    /// `entity`'s hull in the pose of `state`: the topology build's own, or
    /// re-deformed on first use after the pose changed and kept until it
    /// changes again.
    pub(crate) fn of(&mut self, entity: Entity, state: &HullState) -> Option<Arc<DeformedHull>> {
        let built = state.hull.as_ref()?;
        if state.stack_generation == state.hull_stack_generation {
            return Some(built.clone());
        }
        Some(match self.0.get(&entity) {
            Some((g, s, hull)) if *g == state.generation && *s == state.stack_generation => hull.clone(),
            _ => {
                let hull = Arc::new(built.redeform(&*state.deformation));
                self.0.insert(entity, (state.generation, state.stack_generation, hull.clone()));
                hull
            }
        })
    }

    /// Forgets the entities `keep` says are gone.
    pub(crate) fn retain(&mut self, keep: impl Fn(Entity) -> bool) {
        self.0.retain(|e, _| keep(*e));
    }
}

/// A system parameter for ray casts and containment tests against SDF
/// objects as they are deformed now.
///
/// ```no_run
/// # use bevy::prelude::*;
/// # use bevy_nlst::ray_cast::{SdfRayCast, SdfRayCastSettings};
/// fn aim(mut sdf: SdfRayCast, camera: Single<&GlobalTransform, With<Camera>>) {
///     let ray = Ray3d::new(camera.translation(), camera.forward());
///     if let Some((entity, hit)) = sdf.cast_ray(ray, &SdfRayCastSettings::default()) {
///         info!("looking at {entity} at {} m", hit.distance);
///     }
/// }
/// ```
#[derive(SystemParam)]
pub struct SdfRayCast<'w, 's> {
    shapes: Query<
        'w,
        's,
        (
            Entity,
            &'static SdfShape,
            &'static ComputedSdfHull,
            &'static GlobalTransform,
            Option<&'static InheritedVisibility>,
        ),
    >,
    sdfs: Res<'w, Assets<Sdf>>,
    settings: Res<'w, NlstSettings>,
    hulls: ResMut<'w, PosedHulls>,
}

/// What a query needs of one shape.
struct Posed<'a> {
    /// The shape's program, rebased where its hull is.
    program: &'a nlst::sdf::SdfProgram,
    state: &'a HullState,
    hull: Arc<DeformedHull>,
    placement: Placement,
}

impl SdfRayCast<'_, '_> {
    /// The nearest shape the ray meets within the settings, and where.
    pub fn cast_ray(&mut self, ray: Ray3d, settings: &SdfRayCastSettings) -> Option<(Entity, SdfRayHit)> {
        let trace_settings = self.settings.trace_settings().unwrap_or_default();
        let origin = ray.origin.as_dvec3();
        let dir = ray.direction.as_vec3().as_dvec3();
        let angle = if settings.angular_tolerance.is_finite() { settings.angular_tolerance.max(0.0) } else { 0.0 };
        let world_ray = Ray::perspective(origin, dir, angle as f64);
        let mut best: Option<(Entity, SdfRayHit)> = None;
        self.forget_despawned();
        let entities: Vec<Entity> = self.shapes.iter().map(|(e, ..)| e).collect();
        for entity in entities {
            if !(settings.filter)(entity) {
                continue;
            }
            let Some(posed) = self.posed(entity, settings.include_hidden) else { continue };
            let target = TraceTarget {
                sdf: posed.program,
                deformation: &posed.state.deformation,
                hull: &posed.hull,
                rest_hull: &posed.hull,
            };
            let r = trace_placed(&target, &posed.placement, &world_ray, Method::Nlst, &trace_settings);
            let distance = r.t as f32;
            let nearer = best.is_none_or(|(_, b)| distance < b.distance);
            if r.outcome == Outcome::Hit && r.t.is_finite() && distance <= settings.max_distance && nearer {
                let point = (origin + dir.normalize() * r.t).as_vec3();
                best = Some((entity, SdfRayHit { point, normal: r.normal.as_vec3(), distance }));
            }
        }
        best
    }

    /// Whether `point` (world space) lies inside `entity`'s shape as it is
    /// deformed now. `false` for an entity that is not a drawn SDF object, or
    /// where the deformation cannot be inverted at the point (a fold-over).
    pub fn contains(&mut self, entity: Entity, point: Vec3) -> bool {
        let Some(posed) = self.posed(entity, true) else { return false };
        let local = posed.placement.world_from_object.inverse().transform_point3(point.as_dvec3());
        let bounds = posed.hull.bounds();
        // The shape lies inside its deformed hull.
        if !local.is_finite() || local.cmplt(bounds.min).any() || local.cmpgt(bounds.max).any() {
            return false;
        }
        // From the nearest hull vertex, whose rest point is known, along the
        // straight line to the point (one branch of the inverse).
        let Some(nearest) = (0..posed.hull.world.len()).min_by(|&a, &b| {
            posed.hull.world[a].distance_squared(local).total_cmp(&posed.hull.world[b].distance_squared(local))
        }) else {
            return false;
        };
        let size = posed.program.size();
        let inverse = InverseSettings { tolerance: 1e-7 * size, ..InverseSettings::default() };
        let (from, from_rest) = (posed.hull.world[nearest], posed.hull.rest[nearest]);
        let mut evals = 0;
        match invert_along(&*posed.state.deformation, from, from_rest, local, 8, &inverse, &mut evals) {
            Ok(rest) => posed.program.distance(rest) < 0.0,
            Err(_) => false,
        }
    }

    fn forget_despawned(&mut self) {
        let shapes = &self.shapes;
        self.hulls.retain(|e| shapes.contains(e));
    }

    /// `entity`'s shape, state, hull in its current pose and placement.
    fn posed(&mut self, entity: Entity, include_hidden: bool) -> Option<Posed<'_>> {
        let (_, shape, computed, transform, visibility) = self.shapes.get(entity).ok()?;
        if !include_hidden && visibility.is_some_and(|v| !v.get()) {
            return None;
        }
        let state = computed.state.as_ref().filter(|s| s.gpu.is_some())?;
        let sdf = self.sdfs.get(&shape.0)?;
        let hull = self.hulls.of(entity, state)?;
        let affine = transform.affine();
        // A rebased object's hull and stack are in the space of its origin.
        let world_from_object = DAffine3::from_cols_array(&affine.to_cols_array().map(f64::from))
            * DAffine3::from_translation(state.origin());
        let program = state.rebased.as_ref().map_or(sdf.program(), |(_, p)| &**p);
        Some(Posed { program, state, hull, placement: Placement { world_from_object } })
    }
}

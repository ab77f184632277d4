//! `NlstGizmosPlugin` (feature `gizmos`): what shapes the SDF objects, drawn
//! with Bevy's gizmos: each object's deformed hull as a wireframe (re-deformed
//! on the CPU once per pose while shown, as for ray casts), its rest bounds,
//! each Kelvinlet effector's radius and motion, each twist and bend
//! effector's axis, each lattice cage's control points and grid, each skin's
//! bones as posed. What is drawn is chosen by the [`NlstGizmos`] resource.

use bevy::color::palettes::css;
use bevy::prelude::*;

use crate::components::{ComputedSdfHull, DeformerOf, SdfDeformer, SdfShape};
use crate::effector::KelvinletEffector;
use crate::lattice_cage::{LatticeCage, LatticePoint};
use crate::ray_cast::PosedHulls;
use crate::warp_effector::{BendEffector, TwistEffector};

/// Draws [`NlstGizmos`] after the hulls are updated.
#[derive(Default)]
pub struct NlstGizmosPlugin;

impl Plugin for NlstGizmosPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<NlstGizmos>().register_type::<NlstGizmos>().add_systems(
            PostUpdate,
            draw_gizmos.after(crate::NlstSystems::UpdateHulls).run_if(|g: Res<NlstGizmos>| g.any()),
        );
    }
}

/// Which gizmos [`NlstGizmosPlugin`] draws, and in which colours.
#[derive(Resource, Reflect, Clone, Debug, PartialEq)]
#[reflect(Resource, Default)]
pub struct NlstGizmos {
    /// Each object's deformed hull as a wireframe (costs a CPU re-deform of
    /// the hull per pose of an animated object while on).
    pub hulls: bool,
    /// Each object's culling bounds (its `Aabb`: the rest hull's box, or a
    /// deformed object's bound of where its hull can be at this pose).
    pub bounds: bool,
    /// Effectors: a Kelvinlet's radius and its motion since rest; a twist's
    /// or bend's axis (and a bend's direction).
    pub effectors: bool,
    /// Lattice cages: their control points and the grid between them.
    pub lattices: bool,
    /// Skin layers: each bone's segment as its joint poses it, a dot at its head.
    pub skins: bool,
    /// The hull wireframes' colour.
    pub hull_color: Color,
    /// The effectors' and lattices' colour.
    pub effector_color: Color,
}

impl Default for NlstGizmos {
    fn default() -> Self {
        NlstGizmos {
            hulls: false,
            bounds: false,
            effectors: true,
            lattices: true,
            skins: true,
            hull_color: css::DEEP_SKY_BLUE.into(),
            effector_color: css::ORANGE.into(),
        }
    }
}

impl NlstGizmos {
    fn any(&self) -> bool {
        self.hulls || self.bounds || self.effectors || self.lattices || self.skins
    }
}

type Effectors<'w, 's> = Query<
    'w,
    's,
    (
        &'static GlobalTransform,
        &'static DeformerOf,
        Option<&'static KelvinletEffector>,
        Option<&'static TwistEffector>,
        Option<&'static BendEffector>,
    ),
    Or<(With<KelvinletEffector>, With<TwistEffector>, With<BendEffector>)>,
>;

#[allow(clippy::too_many_arguments)]
fn draw_gizmos(
    settings: Res<NlstGizmos>,
    mut gizmos: Gizmos,
    shapes: Query<
        (Entity, &ComputedSdfHull, &GlobalTransform, Option<&bevy::camera::primitives::Aabb>),
        With<SdfShape>,
    >,
    effectors: Effectors,
    cages: Query<(&LatticeCage, &DeformerOf, Option<&Children>)>,
    points: Query<(&LatticePoint, &GlobalTransform)>,
    layers: Query<(&SdfDeformer, &DeformerOf)>,
    globals: Query<&GlobalTransform>,
    mut hulls: ResMut<PosedHulls>,
) {
    if settings.hulls {
        hulls.retain(|e| shapes.contains(e));
        for (entity, computed, placed, _) in &shapes {
            let Some(hull) = computed.state.as_ref().and_then(|state| hulls.of(entity, state)) else { continue };
            let origin = computed.state.as_ref().map_or(nlst::glam::DVec3::ZERO, |s| s.origin());
            let world = |i: u32| placed.transform_point((hull.world[i as usize] + origin).as_vec3());
            for t in &hull.triangles {
                let [a, b, c] = t.map(world);
                gizmos.linestrip([a, b, c, a], settings.hull_color);
            }
        }
    }
    if settings.bounds {
        for (_, _, placed, aabb) in &shapes {
            if let Some(aabb) = aabb {
                let local =
                    Transform::from_translation(aabb.center.into()).with_scale(2.0 * Vec3::from(aabb.half_extents));
                gizmos.cube(placed.mul_transform(local), settings.hull_color);
            }
        }
    }
    if settings.effectors {
        let color = settings.effector_color;
        for (at, shape, kelvinlet, twist, bend) in &effectors {
            let Ok(shape_at) = globals.get(shape.0) else { continue };
            let origin = at.translation();
            if let Some(k) = kelvinlet {
                // The radius is in the shape's units.
                let scale = shape_at.affine().matrix3.x_axis.length();
                gizmos.sphere(Isometry3d::from_translation(origin), k.radius * scale, color);
                if let Some(rest) = k.rest {
                    gizmos.arrow(shape_at.transform_point(rest.translation), origin, color);
                }
            }
            if twist.is_some() || bend.is_some() {
                let axis = Vec3::from(at.affine().matrix3.y_axis);
                gizmos.line(origin - axis, origin + axis, color);
            }
            if bend.is_some() {
                gizmos.arrow(origin, origin + 0.5 * Vec3::from(at.affine().matrix3.x_axis), color);
            }
        }
    }
    if settings.lattices {
        for (cage, shape, children) in &cages {
            let Ok(shape_at) = globals.get(shape.0) else { continue };
            let r = cage.resolution;
            if r.cmplt(UVec3::splat(2)).any() || r.cmpgt(UVec3::splat(nlst::deform::MAX_FFD_RESOLUTION)).any() {
                continue;
            }
            // Every point where it is: moved ones at their entities, the rest on the grid.
            let index = |p: UVec3| (p.x + r.x * (p.y + r.y * p.z)) as usize;
            let mut at: Vec<Vec3> = (0..r.z)
                .flat_map(|k| (0..r.y).flat_map(move |j| (0..r.x).map(move |i| UVec3::new(i, j, k))))
                .map(|p| shape_at.transform_point(cage.rest_point(p)))
                .collect();
            for (point, placed) in children.into_iter().flatten().filter_map(|&c| points.get(c).ok()) {
                if point.0.cmplt(r).all() {
                    at[index(point.0)] = placed.translation();
                }
            }
            for (i, &p) in at.iter().enumerate() {
                gizmos.sphere(Isometry3d::from_translation(p), 0.02, settings.effector_color);
                let ijk = UVec3::new(i as u32 % r.x, (i as u32 / r.x) % r.y, i as u32 / (r.x * r.y));
                for step in [UVec3::X, UVec3::Y, UVec3::Z] {
                    let next = ijk + step;
                    if next.cmplt(r).all() {
                        gizmos.line(p, at[index(next)], settings.effector_color);
                    }
                }
            }
        }
    }
    if settings.skins {
        // The pose the layer holds (as traced), from the shape's space.
        for (layer, shape) in &layers {
            let (nlst::deform::Deformer::Skin(skin), Ok(shape_at)) = (&layer.deformer, globals.get(shape.0)) else {
                continue;
            };
            for joint in &skin.joints {
                let [head, tail] = [joint.head, joint.tail]
                    .map(|p| shape_at.transform_point(joint.matrix.transform_point3(p).as_vec3()));
                gizmos.line(head, tail, settings.effector_color);
                gizmos.sphere(Isometry3d::from_translation(head), 0.02, settings.effector_color);
            }
        }
    }
}

//! A free-form lattice whose control points are entities: a
//! [`LatticeCage`] deformer entity (attached to its shape by
//! [`DeformerOf`]) and one [`LatticePoint`] child per control point that
//! moves. A point's displacement is where its entity is, in the shape's
//! space, less its rest position on the cage's grid, so points can be
//! dragged, parented to joints, or animated like any entity.

use bevy::prelude::*;
use nlst::deform::{Deformer, FfdLattice, MAX_FFD_RESOLUTION};

use crate::components::{DeformerOf, SdfDeformer};
use crate::effector::{pose_in, world_to_shape};
use crate::hull_update::{EffectorTimes, ms_since};

/// A Bernstein lattice over the box `min..max` of its shape's space, with
/// `resolution` control points per axis (each 2 to 16); its moved points are
/// its [`LatticePoint`] children, the others stay at rest.
///
/// ```
/// # use bevy::prelude::*;
/// # use bevy_nlst::prelude::*;
/// fn setup(mut commands: Commands, column: Entity) {
///     let cage = LatticeCage { min: Vec3::splat(-1.0), max: Vec3::splat(1.0), resolution: UVec3::splat(3) };
///     let (_, points) = cage.spawn(&mut commands, column);
///     // The top corner's entity: move it to pull that corner of the column.
///     commands.entity(points[26]).insert(Transform::from_xyz(1.4, 1.2, 1.0));
/// }
/// ```
#[derive(Component, Reflect, Clone, Debug, PartialEq)]
#[reflect(Component, Default, Clone, Debug, PartialEq)]
#[require(SdfDeformer = SdfDeformer::new(Deformer::Lattice(FfdLattice::new(-nlst::glam::DVec3::ONE, nlst::glam::DVec3::ONE, UVec3::splat(2))), 0))]
pub struct LatticeCage {
    /// The box's lower corner, in the shape's space.
    pub min: Vec3,
    /// Its upper corner.
    pub max: Vec3,
    /// Control points per axis.
    pub resolution: UVec3,
}

impl Default for LatticeCage {
    fn default() -> Self {
        LatticeCage { min: Vec3::splat(-1.0), max: Vec3::splat(1.0), resolution: UVec3::splat(3) }
    }
}

/// One control point of its parent [`LatticeCage`]: `(i, j, k)` on the grid.
#[derive(Component, Reflect, Clone, Copy, Debug, PartialEq, Eq)]
#[reflect(Component, Clone, Debug, PartialEq)]
#[require(Transform)]
pub struct LatticePoint(pub UVec3);

impl LatticeCage {
    /// The rest position of point `index`, in the shape's space.
    pub fn rest_point(&self, index: UVec3) -> Vec3 {
        FfdLattice::grid_point(self.min.as_dvec3(), self.max.as_dvec3(), self.resolution, index).as_vec3()
    }

    fn lattice(&self) -> FfdLattice {
        FfdLattice::new(self.min.as_dvec3(), self.max.as_dvec3(), self.resolution)
    }

    fn resolution_fits(&self) -> bool {
        self.resolution.cmpge(UVec3::splat(2)).all() && self.resolution.cmple(UVec3::splat(MAX_FFD_RESOLUTION)).all()
    }

    /// Spawns the cage on `shape` (a child of it, at its origin) and one
    /// [`LatticePoint`] child per control point at its rest position.
    /// Returns the cage and its points, `x` fastest, then `y`, then `z`
    /// (none where the resolution is out of range).
    pub fn spawn(&self, commands: &mut Commands, shape: Entity) -> (Entity, Vec<Entity>) {
        let cage = commands.spawn((self.clone(), Transform::default(), DeformerOf(shape), ChildOf(shape))).id();
        let r = if self.resolution_fits() { self.resolution } else { UVec3::ZERO };
        let points = (0..r.z)
            .flat_map(|k| (0..r.y).flat_map(move |j| (0..r.x).map(move |i| UVec3::new(i, j, k))))
            .map(|index| {
                let at = Transform::from_translation(self.rest_point(index));
                commands.spawn((LatticePoint(index), at, ChildOf(cage))).id()
            })
            .collect();
        (cage, points)
    }
}

/// Writes each cage's lattice from its points' poses in the shape's space.
/// A resolution out of range keeps the last layer, with a warning; a point
/// outside the grid or whose pose is not finite is left out, with a warning.
pub fn update_lattice_cages(
    mut cages: Query<(Entity, &LatticeCage, &DeformerOf, Option<&Children>, &mut SdfDeformer)>,
    points: Query<(&LatticePoint, &GlobalTransform)>,
    globals: Query<&GlobalTransform>,
    mut warned: Local<bevy::platform::collections::HashSet<Entity>>,
    mut times: ResMut<EffectorTimes>,
) {
    let start = std::time::Instant::now();
    for (entity, cage, shape, children, mut layer) in &mut cages {
        let Ok(shape_global) = globals.get(shape.0) else { continue };
        if !cage.resolution_fits() {
            if warned.insert(entity) {
                warn!(
                    "LatticeCage {entity}: resolution {} is outside 2..={MAX_FFD_RESOLUTION} per axis; the layer keeps its last lattice",
                    cage.resolution
                );
            }
            continue;
        }
        let mut lattice = cage.lattice();
        let mut left_out = false;
        let to_shape = world_to_shape(shape_global);
        for (point, global) in children.into_iter().flatten().filter_map(|&c| points.get(c).ok()) {
            let pose = pose_in(global, &to_shape).filter(|_| point.0.cmplt(cage.resolution).all());
            match pose {
                Some(pose) => lattice.displace(point.0, pose.translation - lattice.rest_point(point.0)),
                None => left_out = true,
            }
        }
        if left_out && warned.insert(entity) {
            warn!("LatticeCage {entity}: a point is outside the grid or its pose is not finite; it is left out");
        }
        let deformer = Deformer::Lattice(lattice);
        if layer.deformer != deformer {
            layer.deformer = deformer;
        }
    }
    times.lattice = ms_since(start);
}

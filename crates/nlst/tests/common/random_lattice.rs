//! A lattice with every control point moved at random: the deformer tests'
//! lattice (`jacobians.rs`, `continuity.rs`, `image_bound.rs` and the GPU's
//! `tests/every_op.rs`).

use nlst::deform::FfdLattice;
use nlst::glam::{DVec3, UVec3};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// A lattice over `min..max` with `resolution` control points per axis,
/// each moved by up to `spread` along each axis, drawn from `seed` (the
/// same lattice on every run).
pub fn random_lattice(min: DVec3, max: DVec3, resolution: UVec3, spread: f64, seed: u64) -> FfdLattice {
    let mut lattice = FfdLattice::new(min, max, resolution);
    let mut rng = SmallRng::seed_from_u64(seed);
    for z in 0..resolution.z {
        for y in 0..resolution.y {
            for x in 0..resolution.x {
                let mut axis = || rng.random_range(-spread..spread);
                let offset = DVec3::new(axis(), axis(), axis());
                lattice.displace(UVec3::new(x, y, z), offset);
            }
        }
    }
    lattice
}

//! # nlst: non-linear sphere tracing of deformed signed distance fields
//!
//! The engine-free math core of `bevy_nlst`. It renders the surface
//! `D({x̂ : f(x̂) = 0})` of a signed distance field `f` bent by a forward
//! deformation `D`, without meshing and without inverting `D`, by tracing the
//! pre-image of each camera ray in rest space (Seyb et al. 2019).
//!
//! - [`sdf`]: SDF trees, their RON format, the flat program both the CPU and the
//!   GPU interpret, and the CPU interpreter.
//! - `baseline` (feature `bench`): the mesh-then-deform renderer the tracers
//!   are measured against.
//! - `bench` (feature `bench`): speed against accuracy for every method, and
//!   the stability suite.
//! - [`deform`]: forward maps with Jacobians (Kelvinlets, skinning, lattices,
//!   warps) and their composition.
//! - [`hull`]: the coarse mesh around a shape that gives each ray its start point.
//! - [`trace`]: the tracers (NLST, the independent reference, the baselines),
//!   sharing one statistics type.
//! - [`frame`]: cameras, whole-frame renders and error metrics between frames.
//! - [`scene`]: a shape, its deformation and a camera, loaded from RON.
//! - [`gpu`]: the packed encoding of an object that the plugin's shaders read.
//!
//! ```
//! use nlst::frame::compare;
//! use nlst::scene::Scene;
//! use nlst::trace::Method;
//!
//! let scene = Scene::from_ron(
//!     r#"Scene(
//!         shape: Sphere(radius: 1.0),
//!         deformations: [Kelvinlet((center: (0.0, 1.0, 0.0), radius: 0.5, brush: Grab(displacement: (0.3, 0.3, 0.0))))],
//!         camera: (eye: (0.0, 0.5, 4.0), target: (0.0, 0.3, 0.0)),
//!     )"#,
//!     "example",
//! )?
//! .prepare()?;
//! let nlst = scene.render(Method::Nlst, 48);
//! let reference = scene.render(Method::Reference, 48);
//! let error = compare(&reference.image(), &nlst.image(), scene.object_size());
//! assert!(nlst.summary().hits > 300 && error.depth_err_p99 < 1e-3);
//! # Ok::<(), nlst::scene::SceneError>(())
//! ```
//!
//! Everything is `f64`: the reference tracer and the finite-difference checks
//! need it, and the GPU path is judged against this crate.

#![warn(missing_docs)]

// The comparisons and benchmarks: not part of what the plugin draws with.
#[cfg(feature = "bench")]
pub mod baseline;
#[cfg(feature = "bench")]
pub mod bench;
pub mod deform;
pub mod frame;
pub mod gpu;
mod gpu_struct;
pub mod hull;
pub mod math;
pub mod scene;
pub mod sdf;
pub mod trace;

pub use glam;

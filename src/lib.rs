//! # bevy_nlst
//!
//! Deformable signed-distance-field objects for the Bevy game engine, drawn
//! without meshing by non-linear sphere tracing (Seyb, Jacobson,
//! Nowrouzezahrai, Jarosz 2019).
//!
//! This crate will hold the Bevy plugin (components, deformation systems, the
//! GPU tracer and compositing). So far it holds the GPU tracer's WGSL
//! ([`shaders`]), which interprets the same encoding as the engine-free math
//! core, the [`nlst`] crate, re-exported here; the core is the CPU reference
//! every GPU result is judged against.

pub mod shaders;

pub use nlst;

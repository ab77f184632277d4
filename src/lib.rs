//! # bevy_nlst
//!
//! Deformable signed-distance-field objects for the Bevy game engine, drawn
//! without meshing by non-linear sphere tracing (Seyb, Jacobson,
//! Nowrouzezahrai, Jarosz 2019).
//!
//! This crate will hold the Bevy plugin (components, deformation systems, the
//! GPU tracer and compositing). Its engine-free math core, the CPU reference
//! every GPU result is judged against, is the [`nlst`] crate, re-exported here.

pub use nlst;

//! Helpers shared by the integration tests (each test binary uses some).
#![allow(dead_code)]
pub mod app;
pub mod gpu;
pub mod points;
pub mod prepass_readback;

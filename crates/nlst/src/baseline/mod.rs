//! The "mesh, then deform" baseline (docs/method.md, section 7): mesh the undeformed
//! SDF at N³, deform the vertices by the same stack, cast rays against the mesh.
//!
//! Its cost per geometry change (sampling, meshing, deforming, building the
//! BVH) is what NLST avoids; its error is the mesh's faceting.

mod mesh;

pub use mesh::{DeformedMesh, MAX_RESOLUTION, MeshError, MeshTimings};

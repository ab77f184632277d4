//! A scene: a shape, its deformation stack and a camera, in one RON file.
//!
//! ```ron
//! Scene(
//!     name: "twisted_bar",
//!     shape: RoundedBox(half_extents: (0.3, 1.4, 0.3), radius: 0.05),
//!     deformations: [Twist((origin: (0, 0, 0), axis: (0, 1, 0), rate: 1.2))],
//!     camera: (eye: (3.5, 1.5, 4.5), target: (0, 0, 0)),
//!     hull: (cell_size: Some(0.08)),     // optional: HullSettings
//!     trace: (tolerance: 0.1),          // optional: TraceSettings
//! )
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::deform::{DeformError, DeformStack};
use crate::frame::{Camera, Frame};
use crate::hull::{DeformedHull, HullError, HullSettings, RestHull};
use crate::sdf::{SdfError, SdfNode, SdfProgram};
use crate::trace::{Method, TraceSettings, TraceTarget};

/// A scene file's contents.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// A name for reports.
    #[serde(default)]
    pub name: String,
    /// The rest-space shape.
    pub shape: SdfNode,
    /// Deformation layers, first applied first.
    #[serde(default)]
    pub deformations: DeformStack,
    /// The view.
    pub camera: Camera,
    /// Hull construction.
    #[serde(default)]
    pub hull: HullSettings,
    /// Tracer controls.
    #[serde(default)]
    pub trace: TraceSettings,
}

/// Why a scene could not be loaded or prepared.
#[derive(Debug, Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Syntax or a parameter of the shape (the path starts with `shape.`).
    #[error(transparent)]
    Sdf(#[from] SdfError),
    /// A deformation parameter.
    #[error("{0}")]
    Deform(#[from] DeformError),
    /// The hull could not be built.
    #[error(transparent)]
    Hull(#[from] HullError),
    /// A camera or trace setting.
    #[error("{0}")]
    Settings(String),
}

/// A scene compiled and ready to trace.
pub struct PreparedScene {
    /// The scene as loaded.
    pub scene: Scene,
    /// The compiled shape.
    pub sdf: SdfProgram,
    /// The rest hull.
    pub rest_hull: RestHull,
    /// The hull deformed (and subdivided) by the stack.
    pub hull: DeformedHull,
    /// The hull undeformed, for the undeformed sphere tracer.
    pub undeformed_hull: DeformedHull,
}

impl Scene {
    /// Parses a scene from RON text; `origin` names it in errors.
    pub fn from_ron(text: &str, origin: &str) -> Result<Scene, SceneError> {
        let scene: Scene = ron::from_str(crate::sdf::without_bom(text)).map_err(|e| SdfError::from_ron(origin, e))?;
        scene.validate()?;
        Ok(scene)
    }

    /// Reads and parses a scene file.
    pub fn load(path: impl AsRef<Path>) -> Result<Scene, SceneError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|source| SceneError::Io { path: path.display().to_string(), source })?;
        Scene::from_ron(&text, &path.display().to_string())
    }

    /// Checks every parameter; errors name the field.
    pub fn validate(&self) -> Result<(), SceneError> {
        self.shape.validate().map_err(|e| match e {
            SdfError::Invalid { path, message } => SdfError::Invalid { path: format!("shape.{path}"), message },
            e => e,
        })?;
        self.deformations.validate()?;
        self.camera.validate().map_err(SceneError::Settings)?;
        self.trace.validate().map_err(SceneError::Settings)?;
        self.hull.validate()?;
        Ok(())
    }

    /// Compiles the shape and builds the hulls.
    pub fn prepare(self) -> Result<PreparedScene, SceneError> {
        self.validate()?;
        let sdf = SdfProgram::compile(&self.shape)?;
        let rest_hull = RestHull::build(&sdf, &self.hull)?;
        let hull = DeformedHull::new(&rest_hull, &self.deformations, &self.hull);
        if hull.stats.dropped_triangles > 0 {
            // Never a silently partial image: each layer is finite in f32, but
            // together they send part of the hull beyond f32's range.
            return Err(SceneError::Settings(format!(
                "deformations: the stack sends {} of the hull's triangles beyond ±{:e} (where f32 cannot hold \
                 their squares) or to NaN; scale the layers down",
                hull.stats.dropped_triangles,
                crate::math::MAX_COORDINATE
            )));
        }
        let undeformed_hull = DeformedHull::new(&rest_hull, &DeformStack::default(), &self.hull);
        Ok(PreparedScene { scene: self, sdf, rest_hull, hull, undeformed_hull })
    }
}

impl PreparedScene {
    /// What the tracers need.
    pub fn target(&self) -> TraceTarget<'_> {
        TraceTarget {
            sdf: &self.sdf,
            deformation: &self.scene.deformations,
            hull: &self.hull,
            rest_hull: &self.undeformed_hull,
        }
    }

    /// Renders the scene's camera at `size × size` with `method` and the scene's
    /// trace settings.
    pub fn render(&self, method: Method, size: u32) -> Frame {
        self.render_with(method, size, &self.scene.trace)
    }

    /// Renders with other trace settings.
    pub fn render_with(&self, method: Method, size: u32, settings: &TraceSettings) -> Frame {
        Frame::render(&self.target(), &self.scene.camera, size, size, method, settings)
    }

    /// The size depth errors are relative to: the rest shape's bounds diagonal.
    pub fn object_size(&self) -> f64 {
        self.sdf.size()
    }
}

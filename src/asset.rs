//! The [`Sdf`] asset: an SDF tree compiled to the program both interpreters run,
//! loaded from `.sdf.ron` files or built in code.

use bevy::asset::io::Reader;
use bevy::asset::{AssetLoader, LoadContext};
use bevy::prelude::*;
use nlst::sdf::{SdfError, SdfNode, SdfProgram};

/// A shape: its tree and the compiled program. Invalid trees never become
/// assets: loading fails with an error naming the field and location.
#[derive(Asset, TypePath, Clone, Debug)]
pub struct Sdf {
    node: SdfNode,
    program: SdfProgram,
}

impl Sdf {
    /// Validates and compiles a tree built in code.
    pub fn new(node: SdfNode) -> Result<Self, SdfError> {
        let program = SdfProgram::compile(&node)?;
        Ok(Sdf { node, program })
    }

    /// The tree.
    pub fn node(&self) -> &SdfNode {
        &self.node
    }

    /// The compiled program.
    pub fn program(&self) -> &SdfProgram {
        &self.program
    }
}

/// Loads `.sdf.ron` files (one [`SdfNode`] tree each).
#[derive(Default, TypePath)]
pub struct SdfLoader;

impl AssetLoader for SdfLoader {
    type Asset = Sdf;
    type Settings = ();
    type Error = SdfLoadError;

    async fn load(
        &self,
        reader: &mut dyn Reader,
        _: &(),
        load_context: &mut LoadContext<'_>,
    ) -> Result<Sdf, SdfLoadError> {
        let mut bytes = Vec::new();
        reader.read_to_end(&mut bytes).await.map_err(|e| SdfLoadError::Io(e.to_string()))?;
        let text = std::str::from_utf8(&bytes).map_err(|e| SdfLoadError::Io(e.to_string()))?;
        let origin = load_context.path().to_string();
        let node = SdfNode::from_ron(text, &origin)?;
        Ok(Sdf::new(node)?)
    }

    fn extensions(&self) -> &[&str] {
        &["sdf.ron"]
    }
}

/// Why an `.sdf.ron` file did not load.
#[derive(Debug, thiserror::Error)]
pub enum SdfLoadError {
    /// The file could not be read.
    #[error("could not read the SDF file: {0}")]
    Io(String),
    /// Syntax or a parameter, with its location.
    #[error(transparent)]
    Sdf(#[from] SdfError),
}

use thiserror::Error;

/// A deformation parameter out of range; `path` names the layer and field,
/// e.g. `deformations[1].Kelvinlet.radius`.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{path}: {message}")]
pub struct DeformError {
    /// Where: layer index, kind and field.
    pub path: String,
    /// What is wrong and what was given.
    pub message: String,
}

impl DeformError {
    pub(crate) fn at(path: impl Into<String>, message: impl Into<String>) -> Self {
        DeformError { path: path.into(), message: message.into() }
    }
}

/// Checks used by every deformer's `validate`.
pub(crate) fn require(ok: bool, path: &str, field: &str, message: impl FnOnce() -> String) -> Result<(), DeformError> {
    if ok { Ok(()) } else { Err(DeformError::at(format!("{path}.{field}"), message())) }
}

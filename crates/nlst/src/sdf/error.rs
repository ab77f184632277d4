use thiserror::Error;

/// Why an SDF could not be loaded or compiled. Each variant says where.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SdfError {
    /// The text is not valid RON for an SDF tree (syntax, unknown primitive,
    /// missing or unknown field).
    #[error("{origin}:{line}:{column}: {message}")]
    Parse {
        /// The file name, or `<string>`.
        origin: String,
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// What the parser expected.
        message: String,
    },
    /// A parameter is out of range: `path` names the node and field, e.g.
    /// `SmoothUnion.children[1].Sphere.radius`.
    #[error("{path}: {message}")]
    Invalid {
        /// Where in the tree, as node names, child fields and indices.
        path: String,
        /// What is wrong and what was given.
        message: String,
    },
    /// The program exceeds a size limit ([`super::MAX_INSTRUCTIONS`],
    /// [`super::MAX_CONSTANTS`]).
    #[error("the shape needs {needed} {what}; the limit is {limit}: simplify it or split it into several objects")]
    TooLarge {
        /// `instructions` or `constants`.
        what: &'static str,
        /// How many it needs.
        needed: usize,
        /// The limit.
        limit: usize,
    },
    /// The tree is too deep for the interpreters' value stack.
    #[error(
        "the shape needs a value stack of {needed} entries; the interpreters hold {limit}: flatten nested operations"
    )]
    TooDeep {
        /// The depth the program needs.
        needed: usize,
        /// [`super::MAX_STACK`].
        limit: usize,
    },
}

impl SdfError {
    /// Converts a RON error into a [`SdfError::Parse`] naming `origin`.
    pub fn from_ron(origin: &str, e: ron::error::SpannedError) -> Self {
        SdfError::Parse {
            origin: origin.to_string(),
            line: e.span.start.line,
            column: e.span.start.col,
            message: e.code.to_string(),
        }
    }
}

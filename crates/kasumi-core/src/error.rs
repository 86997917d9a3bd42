//! Errors of the core.

use thiserror::Error;

/// A parameter of the scene model is out of range; `path` names it (`materials[2].albedo`).
#[derive(Clone, Debug, PartialEq, Eq, Error)]
#[error("{path}: {reason}")]
pub struct ModelError {
    /// Where in the scene the bad value is.
    pub path: String,
    /// What is wrong and what is expected.
    pub reason: String,
}

impl ModelError {
    /// An error at `path`.
    pub fn new(path: impl Into<String>, reason: impl Into<String>) -> Self {
        Self { path: path.into(), reason: reason.into() }
    }

    /// The same error below `prefix` (`volumes[3]` + `transform` → `volumes[3].transform`).
    #[must_use]
    pub fn within(self, prefix: &str) -> Self {
        Self { path: format!("{prefix}.{}", self.path), reason: self.reason }
    }
}

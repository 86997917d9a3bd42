//! Progress reporting and cancellation for long renders.
//!
//! Renderers call [`Progress::advance`] as work units (tiles, volumes, …) finish and poll
//! [`Progress::is_cancelled`] between units; when it answers `true` they stop and return
//! [`Cancelled`]. A render of several stages (the splat method's light pass, view pass and
//! compositor) names each as it starts with [`Progress::stage`]; `advance` then counts that
//! stage's units. The CLI wraps a progress bar in this trait, the viewer a cancel flag.
//! Implementations must be cheap and thread-safe: renderers call them from rayon workers.

use thiserror::Error;

/// Receives progress from a render and may ask it to stop.
pub trait Progress: Sync {
    /// `done` of `total` work units are finished (monotone in `done`, `total` fixed per render).
    fn advance(&self, done: u64, total: u64);

    /// True when the caller wants the render to stop as soon as possible.
    fn is_cancelled(&self) -> bool;

    /// A stage named `name` starts; the following [`Progress::advance`] calls count its
    /// units. Single-stage renders never call it.
    fn stage(&self, _name: &str) {}
}

/// Reports nothing and never cancels.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn advance(&self, _done: u64, _total: u64) {}

    fn is_cancelled(&self) -> bool {
        false
    }
}

/// The render was cancelled through [`Progress::is_cancelled`] before it finished.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Error)]
#[error("the render was cancelled")]
pub struct Cancelled;

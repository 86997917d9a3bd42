//! A study's measured points: what `kasumi study` writes (`points.json`, `points.csv`) and what
//! the viewer reads to place the current frame on the scene's speed–accuracy chart.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::metrics::pareto_front;
use crate::pipeline::SplatSettings;

/// One method at one setting on one scene, measured: a row of `points.csv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StudyPoint {
    /// Scene name (the file's stem, or `core:NAME`).
    pub scene: String,
    /// `splat`, `reference` or `mitsuba`.
    pub method: String,
    /// Short name of the setting, unique within the scene (`default`, `bias=4`, `spp=1,step=1`).
    pub label: String,
    /// Every setting of the method, as JSON (the full `SplatSettings`, or the reference's and
    /// Mitsuba's numbers).
    pub settings: String,
    /// The swept parameter's value, for stability sweeps; empty otherwise.
    pub param: Option<f64>,
    /// Wall-clock seconds of the render (load and metrics excluded); for a reference compared on
    /// tiles, its time on the tiles scaled to the film as `kasumi table` does.
    pub wall_seconds: f64,
    /// CPU seconds of the render, all threads (`None` off Linux, or for Mitsuba's process).
    pub cpu_seconds: Option<f64>,
    /// relL2 against the converged reference.
    pub rel_l2: f64,
    /// relL2 after averaging 4×4 pixel blocks (Monte Carlo noise filtered out).
    pub rel_l2_blocks: f64,
    /// Mean FLIP over the scene's background at its exposure.
    pub flip: f64,
    /// Peak resident memory of the process during the render, bytes.
    pub peak_memory_bytes: Option<u64>,
    /// Splats drawn (splat method only).
    pub splats: Option<usize>,
    /// Pixels with NaN, ∞ or negative values, and black holes where the reference is lit.
    pub faulty_pixels: usize,
    /// On the Pareto front of time against relL2 among the scene's points.
    pub on_front: bool,
    /// The point's thumbnail and error map, relative to the scene's folder.
    pub thumbnail: String,
    /// The error map (|a − r| over the reference's peak, false colour), relative to the folder.
    pub error_map: String,
}

impl StudyPoint {
    /// The splat settings of a splat point (`None` for other methods or unreadable settings).
    #[must_use]
    pub fn splat_settings(&self) -> Option<SplatSettings> {
        (self.method == "splat").then(|| serde_json::from_str(&self.settings).ok()).flatten()
    }
}

/// Marks the Pareto front of wall seconds against relL2 ([`pareto_front`]).
pub fn mark_front(points: &mut [StudyPoint]) {
    let pairs: Vec<(f64, f64)> = points.iter().map(|p| (p.wall_seconds, p.rel_l2)).collect();
    for p in points.iter_mut() {
        p.on_front = false;
    }
    for i in pareto_front(&pairs) {
        points[i].on_front = true;
    }
}

/// Why a `points.json` could not be read.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a list of study points.
    #[error("{path}: not a kasumi study points.json: {source}")]
    Format {
        /// The file.
        path: String,
        /// The cause.
        source: serde_json::Error,
    },
}

/// Reads a `points.json` written by `kasumi study`.
pub fn read_json(path: &Path) -> Result<Vec<StudyPoint>, StudyError> {
    let text =
        std::fs::read_to_string(path).map_err(|source| StudyError::Io { path: path.display().to_string(), source })?;
    serde_json::from_str(&text).map_err(|source| StudyError::Format { path: path.display().to_string(), source })
}

/// The `points.json` of the trade-off study of the scene whose file stem is `stem`, looked for
/// where `kasumi study` writes by default: `study/<stem>/` and `docs/study/<stem>/` under each
/// of `roots` (the working folder, the scene's folder).
#[must_use]
pub fn find(stem: &str, roots: &[&Path]) -> Option<std::path::PathBuf> {
    roots
        .iter()
        .flat_map(|r| ["study", "docs/study"].map(|d| r.join(d).join(stem).join("points.json")))
        .find(|p| p.is_file())
}

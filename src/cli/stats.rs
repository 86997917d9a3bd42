//! The `--stats` JSON of `kasumi render`: what ran, on what, how long each stage took, how
//! big the scene was and the process's peak memory.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use kasumi_core::Scene;
use kasumi_core::io::image_io::write_atomic;
use kasumi_core::pipeline::StreamStats;
use kasumi_core::predict::Term;
use serde::Serialize;

/// One render's statistics, written as JSON.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Stats {
    /// The scene file (or the embedded default's name).
    pub scene: String,
    /// The frame of an animated scene; absent for a still.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame: Option<u32>,
    /// Wall-clock seconds from the start of the command to the written image.
    pub total_seconds: f64,
    /// Wall-clock seconds per stage (`load`, `light_pass`, `view_pass`, `composite`,
    /// `reference`, `write`: the stages that ran).
    pub stage_seconds: BTreeMap<String, f64>,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// `reference` or `splat`.
    pub method: String,
    /// `cpu` or `gpu`.
    pub backend: String,
    /// The adapter that composited (`"cpu (N threads)"` on the CPU).
    pub adapter: String,
    /// Paper mode (per-box light pass, clamped straight-alpha blending).
    pub paper_mode: bool,
    /// Placed volumes (instances).
    pub volumes: usize,
    /// Distinct grids (templates).
    pub grids: usize,
    /// Voxels the volumes place (a shared grid counts once per instance).
    pub voxels: usize,
    /// Bytes of grid data and volume records in memory.
    pub scene_bytes: usize,
    /// Lights.
    pub lights: usize,
    /// Peak resident memory of the process (`VmHWM`), bytes; `null` where unknown.
    pub peak_memory_bytes: Option<u64>,
    /// What the splat stages drew (levels per instance, shadow texel, splats; `null` for the
    /// reference).
    pub splat: Option<StreamStats>,
    /// The splat method's relL2 against the converged reference predicted from the scene
    /// alone (`kasumi_core::predict`; `null` for the reference).
    pub predicted_rel_l2: Option<f64>,
    /// The failure regimes behind that prediction, largest first.
    pub predicted_terms: Vec<Term>,
}

impl Stats {
    /// Fills the scene's counts.
    pub fn describe_scene(&mut self, scene: &Scene) {
        let memory = kasumi_scenes::cloud::Memory::of(scene);
        self.volumes = scene.volumes.len();
        self.grids = scene.grids.len();
        self.voxels = scene.voxel_count();
        self.scene_bytes = memory.total_bytes();
        self.lights = scene.lights.len();
    }

    /// Writes the JSON to `path`, atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        let json = serde_json::to_string_pretty(self).context("cannot serialise the statistics")?;
        write_atomic(path, |w| std::io::Write::write_all(w, format!("{json}\n").as_bytes()))?;
        Ok(())
    }
}

/// Peak resident set size of this process in bytes, from `VmHWM` in `/proc/self/status`
/// (Linux); `None` elsewhere.
pub fn peak_memory_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.trim_start_matches("VmHWM:").trim().trim_end_matches("kB").trim().parse().ok()?;
    Some(kib * 1024)
}

/// CPU seconds (user + system, all threads) this process has used, from `/proc/self/stat`
/// (Linux, at the usual 100 ticks a second); `None` elsewhere. Beside wall-clock times it shows
/// how much a loaded machine slowed a run down.
pub fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are the 14th and 15th.
    let rest = stat.rsplit_once(')')?.1;
    let mut fields = rest.split_whitespace().skip(11);
    let utime: f64 = fields.next()?.parse().ok()?;
    let stime: f64 = fields.next()?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

/// Wall-clock and CPU seconds of `f`.
pub fn timed<T>(f: impl FnOnce() -> T) -> (T, f64, Option<f64>) {
    let (t, cpu) = (Instant::now(), cpu_seconds());
    let out = f();
    let cpu = cpu.zip(cpu_seconds()).map(|(a, b)| b - a);
    (out, t.elapsed().as_secs_f64(), cpu)
}

//! `kasumi view --bench`: median frame times of a scripted orbit and a scripted light sweep,
//! headless.
//!
//! It drives the viewer's own code path without a window: the same [`ViewerState`] edits the
//! mouse and the gizmo make ([`ViewerState::edit_orbit`], [`ViewerState::set_light_towards`]),
//! the same [`SplatStages::update`], and the same tone map to 8-bit sRGB that feeds the view
//! texture. Only the texture upload and egui's own painting are missing, which on lavapipe
//! cost well under a millisecond for an 800×600 texture. Each script first renders one
//! untimed frame (buffers grow to their final size), then times [`FRAMES`] edits; the median
//! is reported because it ignores the odd frame the OS takes away.

use std::fmt;
use std::time::Instant;

use glam::Quat;

use crate::ViewerError;
use crate::stages::{Compositor, SplatStages};
use crate::state::ViewerState;

/// Timed frames per script.
pub const FRAMES: usize = 12;

/// Median and spread of one script's frame times.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScriptTimes {
    /// Median seconds per frame.
    pub median: f64,
    /// Fastest frame, seconds.
    pub min: f64,
    /// Slowest frame, seconds.
    pub max: f64,
    /// Median seconds in the light pass, view pass and compositor.
    pub stages: [f64; 3],
}

/// What `--bench` prints.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchReport {
    /// View size in pixels.
    pub size: [u32; 2],
    /// Splats drawn per frame.
    pub splats: usize,
    /// Volumes in the scene.
    pub volumes: usize,
    /// Which compositor ran.
    pub compositor: String,
    /// Camera orbiting the target, 360° over the frames (view pass + compositor per frame).
    pub orbit: ScriptTimes,
    /// Light direction swept about the vertical (light pass + view pass + compositor).
    pub light_sweep: ScriptTimes,
}

impl fmt::Display for BenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "kasumi view --bench: {}×{} view, {} volumes, {} splats, {} frames per script, {} threads, {}",
            self.size[0],
            self.size[1],
            self.volumes,
            self.splats,
            FRAMES,
            std::thread::available_parallelism().map_or(1, usize::from),
            self.compositor,
        )?;
        for (name, t) in [("orbit", &self.orbit), ("light sweep", &self.light_sweep)] {
            writeln!(
                f,
                "{name:>12}: median {:6.1} ms ({:5.1} fps), min {:6.1} ms, max {:6.1} ms; \
                 light pass {:.1} ms, view pass {:.1} ms, compositor {:.1} ms",
                1e3 * t.median,
                1.0 / t.median.max(1e-9),
                1e3 * t.min,
                1e3 * t.max,
                1e3 * t.stages[0],
                1e3 * t.stages[1],
                1e3 * t.stages[2],
            )?;
        }
        Ok(())
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// Runs `edit(state, k)` then one viewer frame, for `k` in `0..FRAMES`, and times each frame.
fn script(
    state: &mut ViewerState,
    stages: &mut SplatStages,
    size: [u32; 2],
    mut edit: impl FnMut(&mut ViewerState, usize) -> Result<(), ViewerError>,
) -> Result<ScriptTimes, ViewerError> {
    let frame = |state: &ViewerState, stages: &mut SplatStages| -> Result<(), ViewerError> {
        state.validate_edits()?;
        stages.update(&state.scene, size, &state.settings)?;
        // The texture the window would upload.
        let rgb = stages.image().to_srgb8(state.scene.background, state.scene.film.exposure);
        std::hint::black_box(rgb);
        Ok(())
    };
    frame(state, stages)?;
    let mut totals = Vec::with_capacity(FRAMES);
    let mut per_stage: [Vec<f64>; 3] = Default::default();
    for k in 0..FRAMES {
        edit(state, k)?;
        let t = Instant::now();
        let before = stages.times();
        frame(state, stages)?;
        totals.push(t.elapsed().as_secs_f64());
        let after = stages.times();
        // A stage that did not run this frame keeps its old time: count it as zero.
        let ran = |a: f64, b: f64| if a == b { 0.0 } else { a };
        per_stage[0].push(ran(after.light_pass, before.light_pass));
        per_stage[1].push(after.view_pass);
        per_stage[2].push(after.composite);
    }
    let min = totals.iter().copied().fold(f64::INFINITY, f64::min);
    let max = totals.iter().copied().fold(0.0, f64::max);
    let [a, b, c] = &mut per_stage;
    Ok(ScriptTimes { median: median(&mut totals), min, max, stages: [median(a), median(b), median(c)] })
}

/// Times the scripted orbit and light sweep on `state` at `size` with `compositor`.
pub fn run(mut state: ViewerState, size: [u32; 2], compositor: Compositor) -> Result<BenchReport, ViewerError> {
    let mut stages = SplatStages::new(compositor);
    let step = core::f32::consts::TAU / FRAMES as f32;
    let orbit = script(&mut state, &mut stages, size, |s, _| {
        s.edit_orbit(|o| o.rotate(step, 0.0));
        Ok(())
    })?;
    let start = state.light_towards(0);
    let light_sweep = script(&mut state, &mut stages, size, |s, k| match start {
        Some(t0) => Ok(s.set_light_towards(0, Quat::from_rotation_y(step * (k + 1) as f32) * t0)?),
        None => Err(ViewerError::Model(kasumi_core::ModelError::new(
            "lights[0]",
            "the light sweep needs a directional light first",
        ))),
    })?;
    Ok(BenchReport {
        size,
        splats: stages.splat_count(),
        volumes: state.scene.volumes.len(),
        compositor: stages.compositor().describe(),
        orbit,
        light_sweep,
    })
}

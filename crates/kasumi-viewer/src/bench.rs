//! `kasumi view --bench`: median frame times of a scripted orbit and a scripted light sweep,
//! headless, in both frame modes (refined, and interactive: the quality used while dragging).
//!
//! It drives the window's own code path without a window: the same [`ViewerState`] edits the
//! mouse and the gizmo make ([`ViewerState::edit_orbit`], [`ViewerState::set_light_towards`]),
//! the same [`ViewerState::frame_settings`] and [`SplatStages::update`] (levels of detail held
//! through the interactive script, as through a drag), and — when an adapter with
//! `FLOAT32_BLENDABLE` exists — the same [`GpuView`] the paint callback uses: upload into the
//! reused buffers, fp32 accumulation, tone map into an 8-bit target of the view's full size,
//! submitted and waited for (no read-back; the window presents instead). What is missing is
//! egui's own drawing of the panel, a few hundred triangles. Without an adapter it times the
//! CPU compositor and the CPU tone map, the window's fallback; on a software rasteriser
//! (lavapipe) each stream goes where the window sends it, to the CPU compositor where
//! [`kasumi_gpu::faster_for`] expects it to be faster.
//!
//! Each script first renders one untimed frame (buffers grow to their final size), then times
//! [`FRAMES`] edits; the median is reported because it ignores the odd frame the OS takes away.

use std::fmt;
use std::time::Instant;

use eframe::wgpu;
use glam::Quat;
use kasumi_core::compositor::CpuCompositor;
use kasumi_gpu::{AdapterRequest, GpuContext, is_software_rasteriser};

use crate::ViewerError;
use crate::gpu_view::{GpuView, Tone};
use crate::stages::{Compositor, SplatStages, StagesRun};
use crate::state::{FrameMode, ViewerState};

/// Timed frames per script.
pub const FRAMES: usize = 12;

/// Format of the bench's stand-in for egui's surface (what eframe picks on lavapipe).
const OUTPUT_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;

/// Median and spread of one script's frame times.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScriptTimes {
    /// Median seconds per frame.
    pub median: f64,
    /// Fastest frame, seconds.
    pub min: f64,
    /// Slowest frame, seconds.
    pub max: f64,
    /// Median seconds in the light pass (0 in frames without one), view pass and compositor
    /// (GPU: upload, accumulation and tone map, waited for).
    pub stages: [f64; 3],
    /// Frames of the script that ran the light pass.
    pub light_passes: usize,
    /// Frames of the script the CPU compositor drew.
    pub cpu_frames: usize,
}

/// Where the bench draws.
#[derive(Debug)]
pub enum BenchCompositor {
    /// The window's GPU view, on a headless device.
    GpuView(Box<GpuContext>),
    /// The CPU compositor (the window's fallback).
    Cpu,
}

/// What `--bench` prints for one frame mode.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchReport {
    /// View size in pixels.
    pub size: [u32; 2],
    /// Internal (rendered) size in pixels.
    pub internal: [u32; 2],
    /// Refined or interactive frames.
    pub mode: FrameMode,
    /// Splats drawn per frame (of the last frame).
    pub splats: usize,
    /// Instances per view level of detail (of the last frame).
    pub per_level: Vec<usize>,
    /// Instances per light level of detail (of the last frame).
    pub per_light_level: Vec<usize>,
    /// Volumes in the scene.
    pub volumes: usize,
    /// Which path ran.
    pub path: String,
    /// Camera orbiting the target, 360° over the frames.
    pub orbit: ScriptTimes,
    /// Light direction swept about the vertical.
    pub light_sweep: ScriptTimes,
}

impl fmt::Display for BenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mode = match self.mode {
            FrameMode::Refined => "refined".to_owned(),
            FrameMode::Interactive => format!("interactive ({}×{} internal)", self.internal[0], self.internal[1]),
        };
        writeln!(
            f,
            "kasumi view --bench, {mode}: {}×{} view, {} volumes, {} splats, instances per view level {:?}, per \
             light level {:?}, {} frames per script, {} threads, {}",
            self.size[0],
            self.size[1],
            self.volumes,
            self.splats,
            self.per_level,
            self.per_light_level,
            FRAMES,
            std::thread::available_parallelism().map_or(1, usize::from),
            self.path,
        )?;
        for (name, t) in [("orbit", &self.orbit), ("light sweep", &self.light_sweep)] {
            writeln!(
                f,
                "{name:>12}: median {:6.1} ms ({:5.1} fps), min {:6.1} ms, max {:6.1} ms; \
                 light pass {:.1} ms ({} of {FRAMES} frames), view pass {:.1} ms, compositor {:.1} ms (the CPU's in \
                 {} of {FRAMES} frames)",
                1e3 * t.median,
                1.0 / t.median.max(1e-9),
                1e3 * t.min,
                1e3 * t.max,
                1e3 * t.stages[0],
                t.light_passes,
                1e3 * t.stages[1],
                1e3 * t.stages[2],
                t.cpu_frames,
            )?;
        }
        Ok(())
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// The GPU view and its stand-in for egui's surface.
struct GpuFrame<'a> {
    context: &'a GpuContext,
    view: GpuView,
    target: wgpu::TextureView,
}

impl<'a> GpuFrame<'a> {
    fn new(context: &'a GpuContext, size: [u32; 2]) -> Self {
        let device = &context.device;
        let (_, target) = kasumi_gpu::render_target(
            device,
            "kasumi bench surface",
            size,
            OUTPUT_FORMAT,
            wgpu::TextureUsages::empty(),
        );
        Self { context, view: GpuView::new(device, OUTPUT_FORMAT), target }
    }
}

/// One window frame: the stages, then the GPU view, or the CPU compositor and tone map (without
/// a GPU view, and where the window would choose it: a software rasteriser's GPU view and a
/// stream the CPU compositor is expected to draw faster).
fn frame(
    state: &ViewerState,
    stages: &mut SplatStages,
    gpu: Option<&mut GpuFrame<'_>>,
    size: [u32; 2],
    mode: FrameMode,
    hold_levels: bool,
) -> Result<(StagesRun, bool), ViewerError> {
    state.validate_edits()?;
    let (settings, internal) = state.frame_settings(mode, size);
    let ran = stages.update(&state.scene, internal, &settings, hold_levels)?;
    let s = &state.scene;
    let gpu = gpu.filter(|g| !(is_software_rasteriser(g.context.adapter_info()) && stages.cpu_is_faster()));
    let on_cpu = gpu.is_none();
    match gpu {
        Some(g) => {
            let t = Instant::now();
            if let (true, Some((view, stream))) = (ran.view, stages.stream()) {
                let (device, queue) = (&g.context.device, &g.context.queue);
                g.view
                    .upload(device, queue, view, stream, settings.compositing)
                    .map_err(crate::stages::StageError::from)?;
            }
            let tone = Tone {
                background: s.background,
                exposure: s.film.exposure,
                view: s.film.view,
                origin: [0.0, 0.0],
                view_size: [size[0] as f32, size[1] as f32],
            };
            g.view
                .render_offscreen(&g.context.device, &g.context.queue, &g.target, &tone)
                .map_err(crate::stages::StageError::from)?;
            stages.set_composite_time(t.elapsed().as_secs_f64());
        }
        None => {
            // The texture the window would upload.
            let rgb = stages.composite()?.to_display8(kasumi_core::ToneMap::of(s));
            std::hint::black_box(rgb);
        }
    }
    Ok((ran, on_cpu))
}

/// Runs `edit(state, k)` then one viewer frame, for `k` in `0..FRAMES`, and times each frame.
fn script(
    state: &mut ViewerState,
    stages: &mut SplatStages,
    mut gpu: Option<&mut GpuFrame<'_>>,
    size: [u32; 2],
    mode: FrameMode,
    mut edit: impl FnMut(&mut ViewerState, usize) -> Result<(), ViewerError>,
) -> Result<ScriptTimes, ViewerError> {
    // The first frame chooses the levels a drag then holds.
    frame(state, stages, gpu.as_deref_mut(), size, mode, false)?;
    let hold = mode == FrameMode::Interactive;
    let mut totals = Vec::with_capacity(FRAMES);
    let mut per_stage: [Vec<f64>; 3] = Default::default();
    let (mut light_passes, mut cpu_frames) = (0, 0);
    for k in 0..FRAMES {
        edit(state, k)?;
        let t = Instant::now();
        let (ran, on_cpu) = frame(state, stages, gpu.as_deref_mut(), size, mode, hold)?;
        totals.push(t.elapsed().as_secs_f64());
        let times = stages.times();
        light_passes += usize::from(ran.light_pass);
        cpu_frames += usize::from(on_cpu);
        per_stage[0].push(if ran.light_pass { times.light_pass } else { 0.0 });
        per_stage[1].push(if ran.view { times.view_pass } else { 0.0 });
        per_stage[2].push(times.composite);
    }
    let min = totals.iter().copied().fold(f64::INFINITY, f64::min);
    let max = totals.iter().copied().fold(0.0, f64::max);
    let [a, b, c] = &mut per_stage;
    Ok(ScriptTimes {
        median: median(&mut totals),
        min,
        max,
        stages: [median(a), median(b), median(c)],
        light_passes,
        cpu_frames,
    })
}

/// Times the scripted orbit and light sweep on `state` at `size` in `mode` on `backend`.
pub fn run(
    mut state: ViewerState,
    size: [u32; 2],
    backend: &BenchCompositor,
    mode: FrameMode,
) -> Result<BenchReport, ViewerError> {
    let mut stages = SplatStages::new(Compositor::Cpu(CpuCompositor::default()));
    let (mut gpu, path) = match backend {
        BenchCompositor::GpuView(context) => (
            Some(GpuFrame::new(context, size)),
            format!(
                "GPU view (the paint callback's passes, headless) on {}{}",
                context.adapter_name(),
                if is_software_rasteriser(context.adapter_info()) {
                    ", or the CPU compositor where faster"
                } else {
                    ""
                }
            ),
        ),
        BenchCompositor::Cpu => (None, "CPU compositor (the window's fallback)".to_owned()),
    };
    let step = core::f32::consts::TAU / FRAMES as f32;
    let orbit = script(&mut state, &mut stages, gpu.as_mut(), size, mode, |s, _| {
        s.edit_orbit(|o| o.rotate(step, 0.0));
        Ok(())
    })?;
    let start = state.light_towards(0);
    let light_sweep = script(&mut state, &mut stages, gpu.as_mut(), size, mode, |s, k| match start {
        Some(t0) => Ok(s.set_light_towards(0, Quat::from_rotation_y(step * (k + 1) as f32) * t0)?),
        None => Err(ViewerError::Model(kasumi_core::ModelError::new(
            "lights[0]",
            "the light sweep needs a directional light first",
        ))),
    })?;
    Ok(BenchReport {
        size,
        internal: state.frame_settings(mode, size).1,
        mode,
        splats: stages.splat_count(),
        per_level: stages.instances_per_level().to_vec(),
        per_light_level: stages.instances_per_light_level().to_vec(),
        volumes: state.scene.volumes.len(),
        path,
        orbit,
        light_sweep,
    })
}

/// Both frame modes on the GPU view when an adapter allows it, else on the CPU compositor.
pub fn run_best(state: ViewerState, size: [u32; 2]) -> Result<Vec<BenchReport>, ViewerError> {
    let backend = match GpuContext::new(&AdapterRequest::from_env()) {
        Ok(context) => BenchCompositor::GpuView(Box::new(context)),
        Err(e) => {
            eprintln!("no GPU adapter ({e}): timing the CPU compositor");
            BenchCompositor::Cpu
        }
    };
    [FrameMode::Interactive, FrameMode::Refined]
        .into_iter()
        .map(|mode| run(state.clone(), size, &backend, mode))
        .collect()
}

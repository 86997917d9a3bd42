//! `kasumi render SCENE -o OUT`: renders a scene file to PNG or EXR, headless.
//!
//! - `--method splat` (default): the paper's method made to converge (light pass → lit volumes
//!   → view sort → compositor), composited with wgpu on a hardware adapter with
//!   `FLOAT32_BLENDABLE` (`KASUMI_ADAPTER` picks one by name), on the faster of lavapipe and
//!   the CPU compositor for the stream on a software rasteriser, else on the CPU with a
//!   warning; `--backend cpu|gpu` forces one (`gpu` fails without an adapter). `--paper-mode` switches to the paper's per-box light pass and clamped
//!   straight-alpha blending (outside the accuracy goals).
//! - `--method reference`: the CPU reference ray marcher, with a progress bar.
//!
//! The output format follows the extension: `.exr` holds premultiplied linear radiance without
//! the background (32-bit float RGBA, alpha = 1 − T); `.png` the tone-mapped sRGB image over
//! the scene's background at the film's exposure. Files are written atomically: a failed
//! render leaves any existing file untouched and no partial file behind.
//!
//! Before any work the render's time and memory are estimated from the scene's sizes
//! ([`work_estimate`], [`memory_needed`]): a render estimated above [`MAX_SECONDS`] is refused
//! unless `--force`, one above `--memory-limit` (default 80% of the machine's memory) always.

use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use glam::{Vec2, Vec3};
use kasumi_core::Image;
use kasumi_core::io::image_io::{self, ImageFormat, ToneMap};
use kasumi_core::light_pass::LightPassSettings;
use kasumi_core::lod::LightLevels;
use kasumi_core::merge::{self, MergeSettings};
use kasumi_core::occlusion::OcclusionSettings;
use kasumi_core::pipeline::{self, Quality, SplatSettings};
use kasumi_core::predict;
use kasumi_core::reference::{self, ReferenceSettings};
use kasumi_core::refine::{RefineSettings, RefineStats};
use kasumi_core::scene::View;
use kasumi_core::{Scene, ViewTransform};
use kasumi_gpu::CompositorKind;
use kasumi_scenes::file::{self, SceneFile, SceneFileError, animation, bytes_text};

use super::compositing::{self, Backend};
use super::paths;
use super::progress::Bar;
use super::stats::{Stats, peak_memory_bytes};
use super::{Subcommand, subcommand};

/// Render a scene file to a PNG or EXR image.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// Scene file (RON, see docs/scene-format.md).
    pub scene: PathBuf,
    /// Output image: .png (tone-mapped over the background) or .exr (linear, premultiplied,
    /// alpha = 1 − T).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Image size WxH, overriding the scene's film (e.g. 800x600).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<[u32; 2]>,
    /// Exposure in stops for PNG output, overriding the scene's film (radiance × 2^STOPS before
    /// the view transform; EXR output is never exposed).
    #[arg(long, value_parser = parse_exposure, value_name = "STOPS", allow_hyphen_values = true)]
    pub exposure: Option<f32>,
    /// View transform for PNG output, overriding the scene's film: `standard` (clamp, sRGB) or
    /// `agx` (highlights desaturate to white instead of clipping; docs/scene-format.md).
    #[arg(long, value_parser = parse_view, value_name = "standard|agx")]
    pub view: Option<ViewTransform>,
    /// Frames of an animated scene to render, `A..B` (inclusive) or `N` (default: its first
    /// frame); each is rendered on its own, so a farm can split the range across processes.
    /// `-o` and `--stats` take `{frame}` or `{frame:04}` in their names (docs/scene-format.md).
    #[arg(long, value_parser = parse_frames, value_name = "A..B|N")]
    pub frames: Option<RangeInclusive<u32>>,
    /// Splat, EXR output: add layers to the EXR, a comma-separated list of `lights` (one RGB
    /// layer `light0`, `light1`, … per light), `ambient`, `emission`, `depth` (`depth.Z`, the
    /// view depth where opacity first reaches 5%), or `all`. The RGB layers add up to the image.
    #[arg(long, value_parser = parse_layers, value_name = "LIST")]
    pub layers: Option<LayerSet>,
    /// Rendering method.
    #[arg(long, value_enum, default_value_t = Method::Splat)]
    pub method: Method,
    /// Where the splat method composites (default: wgpu on a hardware adapter, the faster of
    /// lavapipe and the CPU for the stream on a software one, else the CPU).
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
    /// The paper's look: per-box light pass and clamped straight-alpha blending (splat only).
    #[arg(long)]
    pub paper_mode: bool,
    /// Write timings, sizes and peak memory as JSON to this file.
    #[arg(long, value_name = "STATS.json")]
    pub stats: Option<PathBuf>,
    /// Splat: speed against error, `low`, `medium` or `high` (the default settings), or a
    /// target relL2 such as `0.03`: the cheapest level whose budget, added to the error
    /// predicted for this scene at the finest level, is within it (docs/lod.md §3).
    #[arg(long, value_parser = parse_quality)]
    pub quality: Option<QualityArg>,
    /// Splat: occlusion culling, `off` or its ε (default 0.001: no pixel moves by more than ε
    /// times the brightest source hidden; docs/lod.md §2).
    #[arg(long, value_parser = parse_occlusion, value_name = "off|ε")]
    pub occlusion: Option<Culling>,
    /// Splat: merge each group of many instances of one material into one grid (level of
    /// detail across instances; docs/lod.md §5). `auto` (the default; off with --paper-mode):
    /// cells of about a pixel where the group is nearest, only where that draws less and the
    /// group is not clumped; `off`; or the cells along the group's longest axis, always.
    #[arg(long, value_parser = parse_merge, value_name = "auto|off|CELLS")]
    pub merge: Option<MergeArg>,
    /// Splat: refinement below level 0 (docs/lod.md §6). `auto` (the default; off with
    /// --paper-mode): instances with hard edges, cells thicker than 0.5 optical depths or a
    /// point light within 8 cells are drawn and lit on half cells, resampled exactly, while
    /// those stay at least a pixel wide; `off`; or the most levels, 1 to 4.
    #[arg(long, value_parser = parse_refine, value_name = "auto|off|LEVELS")]
    pub refine: Option<RefineArg>,
    /// Splat: the level the light pass draws each instance at. `separate` (the default) from
    /// the shadow texel at the finest cell, whatever the camera; `follow-view` no finer than
    /// the view draws (faster where the view draws coarse levels, less accurate there;
    /// docs/lod.md §1); `same-as-view` the view level in both passes
    #[arg(long, value_enum, value_name = "RULE")]
    pub light_levels: Option<LightLevelsArg>,
    /// Reference: eye rays per pixel per axis (default 4, i.e. 16 rays a pixel).
    #[arg(long)]
    pub spp: Option<u32>,
    /// Reference: eye-ray step as a fraction of the finest cell along the ray (default 0.25).
    #[arg(long)]
    pub step: Option<f32>,
    /// Render even when the estimated time is above 24 hours.
    #[arg(long)]
    pub force: bool,
    /// Refuse a render whose estimated memory is above this: bytes, or a number with K, M, G
    /// or T (powers of 1024) such as 8G (default: 80% of MemTotal in /proc/meminfo).
    #[arg(long, value_parser = parse_bytes, value_name = "BYTES|NG")]
    pub memory_limit: Option<u64>,
}

/// How to render.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// The CPU reference ray marcher of the physical model.
    Reference,
    /// The splat method (shadow buffers and sorted splats).
    Splat,
}

impl Method {
    fn name(self) -> &'static str {
        match self {
            Self::Reference => "reference",
            Self::Splat => "splat",
        }
    }
}

/// The `render` subcommand.
pub const SUBCOMMAND: Subcommand = subcommand!("render", Args, run);

/// Parses `WxH` (or `W×H`), both sides 1..=16384.
pub fn parse_size(s: &str) -> Result<[u32; 2], String> {
    let (w, h) = s.split_once(['x', 'X', '×']).ok_or_else(|| format!("{s:?} is not WxH, e.g. 800x600"))?;
    let side = |v: &str| match v.trim().parse::<u32>() {
        Ok(n) if (1..=16384).contains(&n) => Ok(n),
        _ => Err(format!("{v:?} in {s:?} must be a whole number of pixels in 1..=16384")),
    };
    Ok([side(w)?, side(h)?])
}

/// Parses `--exposure`: finite stops within the scene file's range.
fn parse_exposure(s: &str) -> Result<f32, String> {
    match s.trim().parse::<f32>() {
        Ok(v) if v.is_finite() && v.abs() <= 64.0 => Ok(v),
        _ => Err(format!("{s:?} must be a number of stops in -64..=64, e.g. -1.5")),
    }
}

/// Parses `--frames`: `A..B` with `A ≤ B` (inclusive, like the scene's `animation.frames`) or `N`.
fn parse_frames(s: &str) -> Result<RangeInclusive<u32>, String> {
    let number = |v: &str| v.trim().parse::<u32>().map_err(|_| format!("{v:?} in {s:?} is not a frame number"));
    let (a, b) = match s.split_once("..") {
        Some((a, b)) => (number(a)?, number(b.trim_start_matches('='))?),
        None => (number(s)?, number(s)?),
    };
    if a > b {
        return Err(format!("{s:?}: the first frame must not come after the last, e.g. 1..120"));
    }
    Ok(a..=b)
}

/// Which layers `--layers` adds to the EXR.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LayerSet {
    lights: bool,
    ambient: bool,
    emission: bool,
    depth: bool,
}

/// The opacity at which `depth.Z` is taken.
const DEPTH_OPACITY: f32 = 0.05;

/// Parses `--layers`: names from `lights`, `ambient`, `emission`, `depth`, `all`.
fn parse_layers(s: &str) -> Result<LayerSet, String> {
    let mut set = LayerSet::default();
    for name in s.split(',').map(str::trim) {
        match name {
            "lights" => set.lights = true,
            "ambient" => set.ambient = true,
            "emission" => set.emission = true,
            "depth" => set.depth = true,
            "all" => set = LayerSet { lights: true, ambient: true, emission: true, depth: true },
            _ => return Err(format!("{name:?} is not a layer; use lights, ambient, emission, depth or all")),
        }
    }
    Ok(set)
}

/// Parses `--view` by the names the scene file uses.
fn parse_view(s: &str) -> Result<ViewTransform, String> {
    ViewTransform::ALL.iter().find(|(_, n)| n.eq_ignore_ascii_case(s.trim())).map(|(v, _)| *v).ok_or_else(|| {
        let names: Vec<_> = ViewTransform::ALL.iter().map(|(_, n)| *n).collect();
        format!("{s:?} is not a view transform; use one of {}", names.join(", "))
    })
}

/// Scenes above this many level-0 voxels get a note that `--merge` exists (the viewer merges
/// them on its own: `kasumi_viewer::state::MERGE_ABOVE_VOXELS`).
const LARGE_SCENE_VOXELS: usize = 20_000_000;

/// `--occlusion`: culling off, or on at this ε.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Culling(pub Option<f32>);

impl Culling {
    /// Sets `settings`' occlusion culling to this (one-pixel texels).
    pub fn apply(self, settings: &mut SplatSettings) {
        settings.occlusion = self.0.map(|epsilon| OcclusionSettings { epsilon, ..OcclusionSettings::default() });
    }
}

/// Parses `off` or an ε in `(0, 1)`.
pub fn parse_occlusion(s: &str) -> Result<Culling, String> {
    if s.trim().eq_ignore_ascii_case("off") {
        return Ok(Culling(None));
    }
    match s.trim().parse::<f32>() {
        Ok(e) if e > 0.0 && e < 1.0 => Ok(Culling(Some(e))),
        _ => Err(format!("{s:?} is not off or an ε in (0, 1) such as 0.001")),
    }
}

/// `--merge`: automatic, off, or a fixed number of cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MergeArg {
    /// [`merge::auto_merge`] for the scene and film.
    Auto,
    /// No merging.
    Off,
    /// This many cells along each group's longest axis, however clumped.
    Cells(u32),
}

/// Parses `auto`, `off` or a cell count in 2..=1024.
pub fn parse_merge(s: &str) -> Result<MergeArg, String> {
    match s.trim().to_ascii_lowercase().as_str() {
        "auto" => Ok(MergeArg::Auto),
        "off" => Ok(MergeArg::Off),
        t => match t.parse::<u32>() {
            Ok(n) if (2..=1024).contains(&n) => Ok(MergeArg::Cells(n)),
            _ => Err(format!("{s:?} is not auto, off or a number of cells from 2 to 1024 such as 256")),
        },
    }
}

/// `--refine`: automatic (one level, a second for cells still thick), off, or the most levels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RefineArg {
    /// [`RefineSettings::default`].
    Auto,
    /// No refinement.
    Off,
    /// At most this many levels.
    Levels(u32),
}

/// Parses `auto`, `off` or a number of levels in 1..=4.
pub fn parse_refine(s: &str) -> Result<RefineArg, String> {
    match s.trim().to_ascii_lowercase().as_str() {
        "auto" => Ok(RefineArg::Auto),
        "off" => Ok(RefineArg::Off),
        t => match t.parse::<u32>() {
            Ok(n) if (1..=4).contains(&n) => Ok(RefineArg::Levels(n)),
            _ => Err(format!("{s:?} is not auto, off or a number of levels from 1 to 4")),
        },
    }
}

/// `--quality`: a level by name, or a target relL2 for the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum QualityArg {
    /// This level.
    Level(Quality),
    /// The cheapest level whose budget plus the scene's predicted error is within this relL2.
    Target(f64),
}

impl QualityArg {
    /// The level for a scene whose splat error at the finest level is predicted at
    /// `predicted`, and whether a target is predicted to be met.
    fn level(self, predicted: f64) -> (Quality, bool) {
        match self {
            Self::Level(q) => (q, true),
            Self::Target(t) => Quality::for_target(t, predicted).map_or((Quality::High, false), |q| (q, true)),
        }
    }
}

/// Parses `low`, `medium`, `high` or a target relL2 in `(0, 1)`.
pub fn parse_quality(s: &str) -> Result<QualityArg, String> {
    if let Some(q) = Quality::ALL.into_iter().find(|q| q.name().eq_ignore_ascii_case(s.trim())) {
        return Ok(QualityArg::Level(q));
    }
    let target: f64 =
        s.trim().parse().map_err(|_| format!("{s:?} is not low, medium, high or a relL2 such as 0.03"))?;
    if !(target > 0.0 && target < 1.0) {
        return Err(format!("target relL2 {target} must be in (0, 1), e.g. 0.03 for 3%"));
    }
    Ok(QualityArg::Target(target))
}

fn run(args: Args) -> Result<()> {
    let start = Instant::now();
    check_args(&args)?;
    let scene_file = file::read(&args.scene)?;
    let read_seconds = start.elapsed().as_secs_f64();
    let frames = args.frames.clone().unwrap_or_else(|| {
        let first = *scene_file.frames().start();
        first..=first
    });
    // Both ends, so a range past the scene's frames or a bad track fails before any frame renders.
    for f in [frames.start(), frames.end()] {
        scene_file.at_frame(*f).map_err(|error| SceneFileError::Model { path: args.scene.clone(), error })?;
    }
    if frames.start() != frames.end() {
        for (flag, path) in std::iter::once(("-o", &args.output)).chain(args.stats.iter().map(|p| ("--stats", p))) {
            if !animation::has_frame(&path.to_string_lossy()) {
                bail!(
                    "{flag} {}: {} frames would all write this one file; put {{frame:04}} in its name, e.g. out/frame_{{frame:04}}.{}",
                    path.display(),
                    frames.end() - frames.start() + 1,
                    path.extension().and_then(|e| e.to_str()).unwrap_or("exr")
                );
            }
        }
    }
    for (name, path) in paths::grids_outside_the_scene_folder(&scene_file) {
        eprintln!(
            "kasumi: note: {}: grid {name:?} reads {}, outside the scene's folder: copying the folder does not take it along",
            args.scene.display(),
            path.display()
        );
    }
    let first = *frames.start();
    for frame in frames {
        let start = if frame == first { start } else { Instant::now() };
        render_frame(&args, &scene_file, frame, start, read_seconds)?;
    }
    Ok(())
}

/// Renders one frame of the scene file to `-o` with `{frame}` replaced; `start` is when its
/// work began, `read_seconds` the time reading the file took.
fn render_frame(args: &Args, scene_file: &SceneFile, frame: u32, start: Instant, read_seconds: f64) -> Result<()> {
    let framed_path = |p: &Path| -> Result<PathBuf> {
        Ok(animation::with_frame(&p.to_string_lossy(), frame)
            .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
            .into())
    };
    let output = framed_path(&args.output)?;
    let stats_path = args.stats.as_deref().map(framed_path).transpose()?;
    let mut stats = Stats {
        scene: args.scene.display().to_string(),
        frame: scene_file.animation.is_some().then_some(frame),
        method: args.method.name().into(),
        backend: CompositorKind::Cpu.name().into(),
        paper_mode: args.paper_mode,
        ..Stats::default()
    };

    let t = Instant::now();
    let model = |error| SceneFileError::Model { path: args.scene.clone(), error };
    let frame_file = scene_file.at_frame(frame).map_err(model)?;
    check_outputs(&args.scene, &frame_file, &output, stats_path.as_deref())?;
    let mut scene = frame_file.build_within(&args.scene, memory_limit(args).0)?;
    if let Some([w, h]) = args.size {
        scene.film.width = w;
        scene.film.height = h;
    }
    if let Some(stops) = args.exposure {
        scene.film.exposure = stops;
    }
    if let Some(view) = args.view {
        scene.film.view = view;
    }
    stats.stage_seconds.insert("load".into(), read_seconds + t.elapsed().as_secs_f64());
    stats.describe_scene(&scene);
    stats.width = scene.film.width;
    stats.height = scene.film.height;

    // One prediction and one set of splat settings per frame: the checks, the warning, the
    // render and the metadata share them.
    let prediction = (args.method == Method::Splat).then(|| predict::predict(&scene, refine_settings(args).as_ref()));
    let predicted = prediction.as_ref().map_or(0.0, |p| p.rel_l2);
    let settings = splat_settings(args, &scene, predicted);
    check_cost(&scene, args, &settings)?;
    if let Some(p) = prediction.filter(|_| !args.paper_mode) {
        warn_if_inaccurate(p, args, &mut stats);
    }
    let (image, layers) = match args.method {
        Method::Reference => (render_reference(&scene, args, &mut stats)?, None),
        Method::Splat => render_splat(&scene, args, &settings, predicted, &mut stats)?,
    };

    let t = Instant::now();
    match layers {
        Some(layers) => {
            let metadata = exr_metadata(args, &scene, &settings, frame);
            image_io::write_exr_layers(&output, &image, &layers, &metadata)?;
        }
        None => image_io::write_image(&output, &image, ToneMap::of(&scene))?,
    }
    stats.stage_seconds.insert("write".into(), t.elapsed().as_secs_f64());
    stats.total_seconds = start.elapsed().as_secs_f64();
    stats.peak_memory_bytes = peak_memory_bytes();
    if let Some(path) = &stats_path {
        stats.write(path)?;
    }
    eprintln!(
        "kasumi: wrote {} ({}×{}, {} on {}, {} volumes, {:.2} s)",
        output.display(),
        stats.width,
        stats.height,
        stats.method,
        stats.adapter,
        stats.volumes,
        stats.total_seconds
    );
    Ok(())
}

/// Refuses contradictory options before any work is done.
fn check_args(args: &Args) -> Result<()> {
    ImageFormat::from_path(&args.output)?;
    if args.method == Method::Reference && args.backend == Some(Backend::Gpu) {
        bail!("the reference renderer runs on the CPU only: drop --backend gpu, or use --method splat");
    }
    if args.method == Method::Reference && args.paper_mode {
        bail!("--paper-mode changes the splat method only: use it with --method splat");
    }
    if args.method == Method::Reference && args.quality.is_some() {
        bail!("--quality sets the splat method's level of detail: use it with --method splat");
    }
    if args.method == Method::Reference && (args.occlusion.is_some() || args.merge.is_some() || args.refine.is_some()) {
        bail!("--occlusion, --merge and --refine change the splat method only: use them with --method splat");
    }
    if args.layers.is_some() {
        if ImageFormat::from_path(&args.output)? != ImageFormat::Exr {
            bail!("--layers writes EXR layers: give -o a .exr name");
        }
        if args.method == Method::Reference || args.paper_mode {
            bail!(
                "--layers splits the physical splat render into parts that add up: drop --method reference and --paper-mode"
            );
        }
    }
    if args.method == Method::Splat && (args.spp.is_some() || args.step.is_some()) {
        bail!("--spp and --step set the reference renderer's quality: use them with --method reference");
    }
    Ok(())
}

/// Refuses outputs that cannot be written or would overwrite the scene, a grid it reads or
/// each other, once the scene file (which names the grids) is read and before it is built.
fn check_outputs(scene: &Path, scene_file: &SceneFile, output: &Path, stats: Option<&Path>) -> Result<()> {
    let inputs = paths::scene_inputs(scene, scene_file);
    let outputs: Vec<_> = std::iter::once(("-o", output)).chain(stats.map(|p| ("--stats", p))).collect();
    paths::check_outputs(&paths::named(&inputs), &outputs)
}

/// The reference settings `args` ask for.
fn reference_settings(args: &Args) -> ReferenceSettings {
    let defaults = ReferenceSettings::default();
    ReferenceSettings { spp: args.spp.unwrap_or(defaults.spp), step: args.step.unwrap_or(defaults.step), ..defaults }
}

/// The splat settings `args` ask for (`--paper-mode`, `--quality`, `--occlusion`, `--merge`,
/// `--refine`) for `scene` at its film size, whose splat error is predicted at `predicted`
/// (for a `--quality` target).
fn splat_settings(args: &Args, scene: &Scene, predicted: f64) -> SplatSettings {
    let mut settings = if args.paper_mode { SplatSettings::paper() } else { SplatSettings::default() };
    if let Some((q, _)) = args.quality.map(|q| q.level(predicted)) {
        let chosen = q.settings();
        // The level's detail, shadow resolution and culling; --paper-mode's ordering and blending stay.
        settings = SplatSettings {
            light: LightPassSettings { mode: settings.light.mode, ..chosen.light },
            compositing: settings.compositing,
            ..chosen
        };
    }
    if let Some(c) = args.occlusion {
        c.apply(&mut settings);
    }
    settings.merge = match (args.merge, args.paper_mode) {
        (Some(MergeArg::Cells(cells)), _) => Some(MergeSettings::with_cells(cells)),
        (Some(MergeArg::Auto), _) | (None, false) => merge::auto_merge(scene, [scene.film.width, scene.film.height]),
        (Some(MergeArg::Off), _) | (None, true) => None,
    };
    settings.refine = refine_settings(args);
    if let (Some(rule), Some(lod)) = (args.light_levels, settings.lod.as_mut()) {
        lod.light_levels = rule.into();
    }
    settings
}

/// The refinement below level 0 `args` ask for (`--refine`, off with `--paper-mode`).
fn refine_settings(args: &Args) -> Option<RefineSettings> {
    match (args.refine, args.paper_mode) {
        (Some(RefineArg::Levels(max_levels)), _) => {
            Some(RefineSettings { max_levels, max_thick_levels: max_levels, ..RefineSettings::default() })
        }
        (Some(RefineArg::Auto), _) | (None, false) => Some(RefineSettings::default()),
        (Some(RefineArg::Off), _) | (None, true) => None,
    }
}

/// `--light-levels`: [`LightLevels`] by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LightLevelsArg {
    /// From the shadow texel at the finest cell, whatever the camera.
    Separate,
    /// No finer than the view draws.
    FollowView,
    /// The view level in both passes.
    SameAsView,
}

impl From<LightLevelsArg> for LightLevels {
    fn from(a: LightLevelsArg) -> Self {
        match a {
            LightLevelsArg::Separate => Self::Separate,
            LightLevelsArg::FollowView => Self::FollowView,
            LightLevelsArg::SameAsView => Self::SameAsView,
        }
    }
}

/// Renders estimated above this many seconds are refused without `--force`: a day, beyond
/// which a render is far more likely a typo (`--spp 100000`, `--step 1e-9`) than meant.
pub const MAX_SECONDS: f64 = 86_400.0;

/// Estimates above this many seconds are printed before the render starts.
const SAY_ABOVE_SECONDS: f64 = 60.0;

/// Reference: seconds per eye-ray sample and light on one thread: 100 ns measured on the
/// box scene of the tests at 400×400 (docs/cli.md); a sample with no light costs as one with
/// one.
const REFERENCE_SECONDS_PER_SAMPLE: f64 = 100e-9;

/// Splat: seconds per drawn voxel on one thread through the light pass, the view pass and the
/// CPU compositor (docs/lod.md measures the passes; docs/cli.md).
const SPLAT_SECONDS_PER_VOXEL: f64 = 400e-9;

/// Instance merging: seconds on one thread per cell of a merged grid (its accumulators made,
/// added up and turned into density: 30–36 ns a cell on two threads for grids of 5–42 M cells)
/// and per source cell deposited on it (12.5 ns: the million-particle cloud's 351 M deposits).
const MERGE_SECONDS_PER_CELL: f64 = 100e-9;
const MERGE_SECONDS_PER_DEPOSIT: f64 = 50e-9;

/// The estimated seconds of the render `args` ask for, and how the estimate was made;
/// `voxels` is [`pipeline::drawn_voxel_estimate`] and `merges` the groups instance merging
/// would merge (splat only).
///
/// Reference: spp² rays per pixel, each sampling every volume it crosses at the finest eye step
/// (`step × finest cell`), summed over the volumes as their pixels on screen times their
/// diagonal over that step, times [`REFERENCE_SECONDS_PER_SAMPLE`] per light. Splat: the voxels level of detail draws
/// ([`pipeline::drawn_voxel_estimate`]) times [`SPLAT_SECONDS_PER_VOXEL`], plus the merged
/// grids' cells and deposits ([`merge::planned`]) at [`MERGE_SECONDS_PER_CELL`] and
/// [`MERGE_SECONDS_PER_DEPOSIT`]. Both divided by the worker threads. Empty space, early ray
/// termination and culling make renders faster, never slower: the estimate is an upper bound
/// within the per-unit costs.
pub fn work_estimate(scene: &Scene, args: &Args, voxels: u64, merges: &[merge::Plan]) -> (f64, String) {
    let threads = rayon::current_num_threads().max(1) as f64;
    let lights = scene.lights.len().max(1) as f64;
    match args.method {
        Method::Reference => {
            let settings = reference_settings(args);
            let finest = scene
                .volumes
                .iter()
                .map(|v| v.transform.cell_size(scene.grid_of(v).dims()).min_element())
                .fold(f32::INFINITY, f32::min);
            let step = f64::from(settings.step) * f64::from(finest);
            // Every volume is sampled along every ray through it, at the finest step: its
            // pixels on screen times its diagonal over the step (overlapping volumes add up).
            let view = scene.view();
            let film = f64::from(scene.film.width) * f64::from(scene.film.height);
            let pixel_steps: f64 = (0..scene.volumes.len())
                .map(|i| {
                    let b = scene.volume_bounds(i);
                    let steps = (f64::from((b.max - b.min).length()) / step).max(1.0);
                    footprint_pixels(&view, b.corners()).min(film) * steps
                })
                .sum();
            let pixel_steps = if pixel_steps.is_finite() { pixel_steps } else { f64::MAX };
            let rays = f64::from(settings.spp).powi(2);
            let seconds = rays * pixel_steps * lights * REFERENCE_SECONDS_PER_SAMPLE / threads;
            let how = format!(
                "{}² rays per pixel × {pixel_steps:.3e} pixel-steps (each volume's pixels on the {}×{} film × its diagonal over the step of {} × the finest cell) × {lights} light(s) × {:.0} ns on {threads} threads",
                settings.spp,
                scene.film.width,
                scene.film.height,
                settings.step,
                REFERENCE_SECONDS_PER_SAMPLE * 1e9
            );
            (seconds, how)
        }
        Method::Splat => {
            let voxels = voxels as f64;
            let cells: f64 = merges.iter().map(|p| p.dims.as_dvec3().element_product()).sum();
            let deposits: f64 = merges.iter().map(|p| p.deposits as f64).sum();
            let seconds = (voxels * SPLAT_SECONDS_PER_VOXEL
                + cells * MERGE_SECONDS_PER_CELL
                + deposits * MERGE_SECONDS_PER_DEPOSIT)
                / threads;
            let mut how =
                format!("{voxels:.3e} voxels drawn × {:.0} ns on {threads} threads", SPLAT_SECONDS_PER_VOXEL * 1e9);
            if !merges.is_empty() {
                how += &format!(
                    ", merging {cells:.3e} cells × {:.0} ns and {deposits:.3e} deposits × {:.0} ns",
                    MERGE_SECONDS_PER_CELL * 1e9,
                    MERGE_SECONDS_PER_DEPOSIT * 1e9
                );
            }
            (seconds, how)
        }
    }
}

/// Pixels of the film that the box with `corners` covers (its projected bounding rectangle,
/// clipped to the film; the whole film when a corner is behind a perspective camera).
fn footprint_pixels(view: &View, corners: [Vec3; 8]) -> f64 {
    let film = Vec2::new(view.width as f32, view.height as f32);
    let mut lo = Vec2::splat(f32::INFINITY);
    let mut hi = Vec2::splat(f32::NEG_INFINITY);
    for c in corners {
        let Some((p, _)) = view.project(c) else { return f64::from(film.x * film.y) };
        lo = lo.min(p);
        hi = hi.max(p);
    }
    let size = (hi.min(film) - lo.max(Vec2::ZERO)).max(Vec2::ZERO);
    // A box smaller than a pixel still costs the pixel it falls in.
    f64::from(size.x.max(1.0)) * f64::from(size.y.max(1.0))
}

/// Bytes of the render `args` ask for, estimated before anything is allocated; `voxels` is
/// [`pipeline::drawn_voxel_estimate`] (splat only).
///
/// Splat: [`pipeline::memory_estimate`], plus, when the GPU may composite, the stream's upload
/// (36 B per voxel; a CPU Vulkan driver such as lavapipe keeps more copies in host memory:
/// docs/lod.md §4) and the target and its read-back (32 B per pixel). Reference: the grids
/// (4 B per value), the per-volume data and its acceleration structure
/// ([`reference::acceleration_memory_bytes`]) and the film (16 B per pixel).
pub fn memory_needed(scene: &Scene, args: &Args, settings: &SplatSettings, voxels: u64) -> Result<u64> {
    let pixels = u64::from(scene.film.width) * u64::from(scene.film.height);
    Ok(match args.method {
        Method::Splat => splat_memory_needed(scene, settings, voxels, args.backend != Some(Backend::Cpu)),
        Method::Reference => {
            let grids: u64 = scene.grids.iter().map(|g| g.channel_bytes()).sum();
            // Measuring the hierarchy reads every instance's grid once (its largest density),
            // which for many instances of a large grid takes longer than the answer is worth:
            // there the bound of a binary tree (2n nodes of 32 B, a 4 B item and a 24 B box per
            // volume) stands in.
            let volumes = scene.volumes.len() as u64;
            let acceleration = if scene.voxel_count() <= 1 << 28 {
                reference::acceleration_memory_bytes(scene)? as u64
            } else {
                volumes * (2 * 32 + 4 + 24)
            };
            grids + acceleration + REFERENCE_BYTES_PER_VOLUME * volumes + 16 * pixels
        }
    })
}

/// Bytes of a splat render of `scene` with `settings`, `voxels` its
/// [`pipeline::drawn_voxel_estimate`]: [`pipeline::memory_estimate`], plus the stream's upload
/// and the target's read-back when the GPU may composite (`gpu`).
pub fn splat_memory_needed(scene: &Scene, settings: &SplatSettings, voxels: u64, gpu: bool) -> u64 {
    let pixels = u64::from(scene.film.width) * u64::from(scene.film.height);
    let core = pipeline::memory_estimate(scene, settings);
    if gpu { core + size_of::<kasumi_core::splat::Splat>() as u64 * voxels + 32 * pixels } else { core }
}

/// Reference: bytes of the marcher's per-volume data besides the hierarchy (grid, material and
/// transform, about 100 B).
const REFERENCE_BYTES_PER_VOLUME: u64 = 128;

/// Parses `--memory-limit`: bytes, or a number with `K`, `M`, `G` or `T` (powers of 1024, an
/// optional `B` or `iB` after it).
pub fn parse_bytes(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let t = t.strip_suffix("iB").or_else(|| t.strip_suffix('B')).unwrap_or(t);
    let (number, unit) = match t.char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => (&t[..i], c.to_ascii_uppercase()),
        _ => (t, ' '),
    };
    let scale: f64 = match unit {
        ' ' => 1.0,
        'K' => 1024.0,
        'M' => 1048576.0,
        'G' => 1073741824.0,
        'T' => 1099511627776.0,
        _ => return Err(format!("{s:?}: the unit must be K, M, G or T (powers of 1024), e.g. 8G")),
    };
    match number.trim().parse::<f64>() {
        Ok(n) if n.is_finite() && n > 0.0 && n * scale < 1.8e19 => Ok((n * scale) as u64),
        _ => Err(format!("{s:?} is not a number of bytes > 0 such as 8G, 512M or 1000000")),
    }
}

/// The memory limit and where it comes from: `--memory-limit`, else
/// [`file::default_memory_limit`].
fn memory_limit(args: &Args) -> (Option<u64>, &'static str) {
    match args.memory_limit {
        Some(l) => (Some(l), "--memory-limit"),
        None => (file::default_memory_limit(), "the default limit, 80% of this machine's memory"),
    }
}

/// Refuses a render whose estimated memory is above the limit, or whose estimated time is
/// above [`MAX_SECONDS`] without `--force`, and says the time when it is above a minute.
fn check_cost(scene: &Scene, args: &Args, settings: &SplatSettings) -> Result<()> {
    // Read the grids' densities once: the estimates share it.
    let voxels = if args.method == Method::Splat { pipeline::drawn_voxel_estimate(scene, settings) } else { 0 };
    let needed = memory_needed(scene, args, settings, voxels)?;
    let (limit, what) = memory_limit(args);
    if let Some(limit) = limit
        && needed > limit
    {
        bail!(
            "{}: the {} render needs an estimated {} of memory, above {} ({what}); make the scene or --size smaller{}, or raise the limit with --memory-limit BYTES|NG (e.g. --memory-limit {}G)",
            args.scene.display(),
            args.method.name(),
            bytes_text(needed),
            bytes_text(limit),
            if args.method == Method::Splat { ", merge its instances (--merge 256)" } else { "" },
            needed.div_ceil(1 << 30)
        );
    }
    let merges = settings.merge.map(|m| merge::planned(scene, &m)).unwrap_or_default();
    let (seconds, how) = work_estimate(scene, args, voxels, &merges);
    if seconds > MAX_SECONDS && !args.force {
        bail!(
            "{}: the {} render would take an estimated {} ({how}), above the limit of {}; lower --spp, raise --step or make --size smaller, or pass --force to render anyway",
            args.scene.display(),
            args.method.name(),
            super::progress::duration_text(seconds),
            super::progress::duration_text(MAX_SECONDS)
        );
    }
    if seconds > SAY_ABOVE_SECONDS {
        eprintln!(
            "kasumi: estimated time: up to {} ({how}); estimated memory: {}",
            super::progress::duration_text(seconds),
            bytes_text(needed)
        );
    }
    Ok(())
}

/// The splat method's accuracy goal: above this predicted relL2 the user is told why.
const WARN_ABOVE_REL_L2: f64 = 0.03;

/// Records the splat method's error predicted from the scene alone ([`predict::predict`]) in
/// the stats and says on stderr which regimes break it when it is above
/// [`WARN_ABOVE_REL_L2`].
fn warn_if_inaccurate(p: predict::Prediction, args: &Args, stats: &mut Stats) {
    if p.rel_l2 > WARN_ABOVE_REL_L2 {
        let terms: Vec<String> = p
            .terms
            .iter()
            .map(|t| format!("{} {} (alone {:.1}%)", t.what, number(t.value), 100.0 * t.rel_l2))
            .collect();
        eprintln!(
            "kasumi: warning: {}: the splat method may be up to {:.1}% relL2 from the converged reference here (goal 3%; predicted from the scene, conservatively): {}; `--method reference` renders the model without that error (docs/ACCURACY.md has the stability maps)",
            args.scene.display(),
            100.0 * p.rel_l2,
            terms.join(", ")
        );
    }
    stats.predicted_rel_l2 = Some(p.rel_l2);
    stats.predicted_terms = p.terms;
}

/// `0.52`, `12.3` or `3.1e-5`: a quantity as the warning shows it.
fn number(x: f64) -> String {
    if x != 0.0 && !(1e-3..1e4).contains(&x.abs()) { format!("{x:.2e}") } else { format!("{x:.3}") }
}

fn render_reference(scene: &Scene, args: &Args, stats: &mut Stats) -> Result<Image> {
    let settings = reference_settings(args);
    stats.adapter = cpu_adapter();
    let t = Instant::now();
    let mut bar = Bar::new("reference");
    let image = reference::render(scene, &settings, &bar);
    bar.finish();
    stats.stage_seconds.insert("reference".into(), t.elapsed().as_secs_f64());
    image.with_context(|| format!("{}: the reference render failed", args.scene.display()))
}

/// The text attributes of a layered EXR: what was rendered and how.
fn exr_metadata(args: &Args, scene: &Scene, settings: &SplatSettings, frame: u32) -> Vec<(&'static str, String)> {
    vec![
        ("scene", args.scene.display().to_string()),
        ("frame", frame.to_string()),
        ("method", args.method.name().into()),
        ("settings", format!("{settings:?}")),
        ("lights", scene.lights.len().to_string()),
        ("layers", "the RGB layers (light0.., ambient, emission) add up to R, G, B; depth.Z is the view depth where opacity first reaches 5% (+inf where it never does)".into()),
    ]
}

/// The splat image and, with `--layers`, its EXR layers.
fn render_splat(
    scene: &Scene,
    args: &Args,
    settings: &SplatSettings,
    predicted: f64,
    stats: &mut Stats,
) -> Result<(Image, Option<Vec<image_io::ExrLayer>>)> {
    if let Some(arg) = args.quality {
        let (q, met) = arg.level(predicted);
        let p = q.point();
        if let QualityArg::Target(target) = arg {
            if met {
                eprintln!(
                    "kasumi: target {:.1}% relL2: predicted {:.1}% here at the finest level, so quality {} (adds at most {}%)",
                    100.0 * target,
                    100.0 * predicted,
                    q.name(),
                    100.0 * q.budget()
                );
            } else {
                eprintln!(
                    "kasumi: warning: {}: target {:.1}% relL2 not reachable by the splat method here (predicted {:.1}% at its finest level, quality high); `--method reference` meets any target",
                    args.scene.display(),
                    100.0 * target,
                    100.0 * predicted
                );
            }
        }
        eprintln!(
            "kasumi: quality {} (adds at most {}% relL2 on the sweep scenes): LOD bias {} px, {} shadow texels per cell, occlusion culling {}",
            q.name(),
            100.0 * q.budget(),
            p.bias,
            p.texels_per_cell,
            p.occlusion.map_or("off".to_string(), |e| format!("at ε = {e}"))
        );
    }
    let voxels = scene.voxel_count();
    if settings.merge.is_none() && voxels > LARGE_SCENE_VOXELS {
        eprintln!(
            "kasumi: {}: {:.0} M voxels at level 0 drawn one by one (nothing to merge, or --merge off): this can take many minutes; --quality low halves the shadow texels",
            args.scene.display(),
            voxels as f64 / 1e6
        );
    }
    let context = || format!("{}: the splat render failed", args.scene.display());
    let t = Instant::now();
    let mut compositor = compositing::compositor(args.backend, settings.tile)?;
    if compositor.gpu_renderer().is_some() {
        stats.stage_seconds.insert("gpu_setup".into(), t.elapsed().as_secs_f64());
    }
    let mut bar = Bar::new("splat");
    let rendered = match args.layers {
        Some(set) => render_layers(&mut compositor, scene, settings, set, &bar).map(|(i, l, t, d)| (i, Some(l), t, d)),
        None => compositing::render(&mut compositor, scene, settings, &bar).map(|(i, t, d)| (i, None, t, d)),
    };
    bar.finish();
    let (image, layers, times, drawn) = rendered.with_context(context)?;
    // Known once the stream is drawn: on a software rasteriser the faster compositor drew it.
    stats.backend = compositor.kind().name().into();
    stats.adapter = compositor.adapter();
    report_merge(args, settings, &drawn.merge);
    report_refine(args, &drawn.refine);
    stats.splat = Some(drawn);
    stats.stage_seconds.insert("light_pass".into(), times.light_pass);
    stats.stage_seconds.insert("view_pass".into(), times.view_pass);
    stats.stage_seconds.insert("composite".into(), times.composite);
    Ok((image, layers))
}

/// Says what refinement below level 0 did, and what the voxel budget left unrefined.
fn report_refine(args: &Args, refined: &RefineStats) {
    let scene = args.scene.display();
    if refined.refined() > 0 {
        eprintln!(
            "kasumi: {scene}: refined {} instance(s) below level 0 (hard edges, thick cells or a point light near): {} → {} voxels; --refine off draws them at their own cells",
            refined.refined(),
            refined.voxels_before,
            refined.voxels_after
        );
    }
    if refined.over_budget > 0 {
        eprintln!(
            "kasumi: {scene}: {} instance(s) would be refined but the budget of {} voxels is spent: they are drawn at their own cells",
            refined.over_budget,
            RefineSettings::default().max_voxels
        );
    }
}

/// Says what the merge did: automatic merges and groups left unmerged as clumped, and fixed
/// merges of clumped groups (which come out too opaque and blurred).
fn report_merge(args: &Args, settings: &SplatSettings, merged: &merge::MergeStats) {
    let Some(m) = settings.merge else { return };
    let scene = args.scene.display();
    if m.max_clumping.is_some() && merged.groups > 0 {
        eprintln!(
            "kasumi: {scene}: merged {} instances into {} grid(s) of {} cells along the longest axis (clumping {:.4}; --merge off draws them one by one)",
            merged.instances, merged.groups, m.cells, merged.clumping
        );
    }
    if merged.refused > 0 {
        eprintln!(
            "kasumi: {scene}: left {} group(s) of instances unmerged: clumped ({:.3} > {}), merged they would come out too opaque and blurred; --merge {} forces it",
            merged.refused,
            merged.clumping,
            merge::AUTO_MAX_CLUMPING,
            m.cells
        );
    } else if m.max_clumping.is_none() && merged.clumping > merge::AUTO_MAX_CLUMPING {
        eprintln!(
            "kasumi: {scene}: warning: the merged instances are clumped ({:.3} > {}): merged they come out too opaque and blurred (docs/lod.md §5); --merge auto leaves such groups alone",
            merged.clumping,
            merge::AUTO_MAX_CLUMPING
        );
    }
}

/// The splat image and the layers of `set`: one stream per part of the source
/// ([`pipeline::splat_stream_parts`]), each composited by the image's compositor, so the RGB
/// layers add up to the image; `depth.Z` from the image's stream on the CPU.
fn render_layers(
    compositor: &mut kasumi_gpu::Compositor,
    scene: &Scene,
    settings: &SplatSettings,
    set: LayerSet,
    progress: &dyn kasumi_core::Progress,
) -> Result<(Image, Vec<image_io::ExrLayer>, pipeline::StageTimes, pipeline::StreamStats)> {
    use kasumi_core::view_pass::SourcePart;
    let mut parts: Vec<(String, SourcePart)> = Vec::new();
    if set.lights {
        parts.extend((0..scene.lights.len()).map(|i| (format!("light{i}"), SourcePart::Light(i))));
    }
    if set.ambient {
        parts.push(("ambient".into(), SourcePart::Ambient));
    }
    if set.emission {
        parts.push(("emission".into(), SourcePart::Emission));
    }
    let kinds: Vec<SourcePart> = parts.iter().map(|(_, p)| *p).collect();
    let mut layers = Vec::with_capacity(parts.len() + 1);
    let mut composite_seconds = 0.0;
    let report = pipeline::splat_stream_parts(scene, settings, &kinds, progress, |i, view, stream| {
        let t = Instant::now();
        let part = compositor.render_reporting(view, stream, settings.compositing, progress)?;
        composite_seconds += t.elapsed().as_secs_f64();
        layers.push(image_io::ExrLayer::rgb(parts[i].0.clone(), &part));
        anyhow::Ok(())
    })?;
    let t = Instant::now();
    let image = compositor.render_reporting(&report.view, &report.stream, settings.compositing, progress)?;
    if set.depth {
        progress.stage("depth");
        let depth =
            kasumi_core::CpuCompositor::new(settings.tile).opacity_depth(&report.view, &report.stream, DEPTH_OPACITY);
        layers.push(image_io::ExrLayer { name: "depth".into(), channels: vec![("Z", depth)] });
    }
    let mut times = report.times;
    times.composite = composite_seconds + t.elapsed().as_secs_f64();
    Ok((image, layers, times, report.stats))
}

fn cpu_adapter() -> String {
    format!("cpu ({} threads)", rayon::current_num_threads())
}

#[cfg(test)]
mod tests {
    use super::parse_size;

    #[test]
    fn sizes_parse_and_bad_ones_say_why() {
        assert_eq!(parse_size("800x600"), Ok([800, 600]));
        assert_eq!(parse_size("12×34"), Ok([12, 34]));
        assert!(parse_size("800").unwrap_err().contains("is not WxH"));
        assert!(parse_size("0x10").unwrap_err().contains("1..=16384"));
    }

    #[test]
    fn qualities_parse_by_name_or_target() {
        use super::QualityArg;
        use kasumi_core::pipeline::Quality;
        assert_eq!(super::parse_quality("Medium"), Ok(QualityArg::Level(Quality::Medium)));
        assert_eq!(super::parse_quality("0.05"), Ok(QualityArg::Target(0.05)));
        assert!(super::parse_quality("0").unwrap_err().contains("(0, 1)"));
        // A target is met from the scene's predicted error plus the level's budget.
        assert_eq!(QualityArg::Target(0.06).level(0.0), (Quality::Low, true));
        assert_eq!(QualityArg::Target(0.06).level(0.02), (Quality::Medium, true));
        assert_eq!(QualityArg::Target(0.06).level(0.057), (Quality::High, true));
        assert_eq!(QualityArg::Target(0.06).level(0.059), (Quality::High, false));
        assert_eq!(QualityArg::Level(Quality::Low).level(0.5), (Quality::Low, true));
        assert!(super::parse_quality("fast").unwrap_err().contains("is not low"));
        assert_eq!(super::parse_occlusion("OFF"), Ok(super::Culling(None)));
        assert_eq!(super::parse_occlusion("0.01"), Ok(super::Culling(Some(0.01))));
        assert!(super::parse_occlusion("1").unwrap_err().contains("(0, 1)"));
    }
}

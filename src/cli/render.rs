//! `kasumi render SCENE -o OUT`: renders a scene file to PNG or EXR, headless.
//!
//! - `--method splat` (default): the paper's method made to converge (light pass → lit volumes
//!   → view sort → compositor), composited with wgpu when an adapter with `FLOAT32_BLENDABLE`
//!   exists (e.g. lavapipe; `KASUMI_ADAPTER` picks one by name), else on the CPU with a warning;
//!   `--backend cpu|gpu` forces one (`gpu` fails without an adapter). `--paper-mode` switches to the paper's per-box light pass and clamped
//!   straight-alpha blending (outside the accuracy goals).
//! - `--method reference`: the CPU reference ray marcher, with a progress bar.
//!
//! The output format follows the extension: `.exr` holds premultiplied linear radiance without
//! the background (32-bit float RGBA, alpha = 1 − T); `.png` the tone-mapped sRGB image over
//! the scene's background at the film's exposure. Files are written atomically: a failed
//! render leaves any existing file untouched and no partial file behind.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use kasumi_core::Scene;
use kasumi_core::image::Image;
use kasumi_core::io::image_io::{self, ImageFormat, ToneMap};
use kasumi_core::light_pass::LightPassSettings;
use kasumi_core::merge::MergeSettings;
use kasumi_core::occlusion::OcclusionSettings;
use kasumi_core::pipeline::{self, Quality, SplatSettings};
use kasumi_core::reference::{self, ReferenceSettings};
use kasumi_scenes::file::SceneFile;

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
    /// Rendering method.
    #[arg(long, value_enum, default_value_t = Method::Splat)]
    pub method: Method,
    /// Where the splat method composites (default: wgpu when an adapter exists, else the CPU).
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
    /// The paper's look: per-box light pass and clamped straight-alpha blending (splat only).
    #[arg(long)]
    pub paper_mode: bool,
    /// Write timings, sizes and peak memory as JSON to this file.
    #[arg(long, value_name = "STATS.json")]
    pub stats: Option<PathBuf>,
    /// Splat: speed against error, `low`, `medium` or `high` (the default settings), or a
    /// target relL2 such as `0.01` (the cheapest level whose budget is within it; docs/lod.md).
    #[arg(long, value_parser = parse_quality)]
    pub quality: Option<Quality>,
    /// Splat: occlusion culling, `off` or its ε (default 0.001: no pixel moves by more than ε
    /// times the brightest source hidden; docs/lod.md §2).
    #[arg(long, value_parser = parse_occlusion, value_name = "off|ε")]
    pub occlusion: Option<Culling>,
    /// Splat: merge each group of many instances of one material into one grid of this many
    /// cells along its longest axis (level of detail across instances; docs/lod.md §5).
    #[arg(long, value_name = "CELLS")]
    pub merge: Option<u32>,
    /// Reference: eye rays per pixel per axis (default 4, i.e. 16 rays a pixel).
    #[arg(long)]
    pub spp: Option<u32>,
    /// Reference: eye-ray step as a fraction of the finest cell along the ray (default 0.25).
    #[arg(long)]
    pub step: Option<f32>,
}

/// How to render.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// The CPU reference ray marcher of the physical model.
    Reference,
    /// The splat method (shadow buffers and sorted splats).
    Splat,
}

/// Where the splat method composites.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Backend {
    /// The multithreaded CPU compositor.
    Cpu,
    /// wgpu (needs an adapter with FLOAT32_BLENDABLE).
    Gpu,
}

impl Method {
    fn name(self) -> &'static str {
        match self {
            Self::Reference => "reference",
            Self::Splat => "splat",
        }
    }
}

impl Backend {
    fn name(self) -> &'static str {
        match self {
            Self::Cpu => "cpu",
            Self::Gpu => "gpu",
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

/// Parses `low`, `medium`, `high` or a target relL2 in `(0, 1)`.
pub fn parse_quality(s: &str) -> Result<Quality, String> {
    if let Some(q) = Quality::ALL.into_iter().find(|q| q.name().eq_ignore_ascii_case(s.trim())) {
        return Ok(q);
    }
    let target: f64 =
        s.trim().parse().map_err(|_| format!("{s:?} is not low, medium, high or a relL2 such as 0.01"))?;
    if !(target > 0.0 && target < 1.0) {
        return Err(format!("target relL2 {target} must be in (0, 1), e.g. 0.01 for 1%"));
    }
    Quality::for_target(target)
        .ok_or_else(|| format!("no level meets {target}: the finest, high, has a budget of {}", Quality::High.budget()))
}

fn run(args: Args) -> Result<()> {
    let start = Instant::now();
    check_args(&args)?;
    let mut stats = Stats {
        scene: args.scene.display().to_string(),
        method: args.method.name().into(),
        backend: args.backend.unwrap_or(Backend::Cpu).name().into(),
        paper_mode: args.paper_mode,
        ..Stats::default()
    };

    let t = Instant::now();
    let scene_file = kasumi_scenes::file::read(&args.scene)?;
    check_outputs(&args, &scene_file)?;
    let mut scene = scene_file.build(&args.scene)?;
    if let Some([w, h]) = args.size {
        scene.film.width = w;
        scene.film.height = h;
    }
    stats.stage_seconds.insert("load".into(), t.elapsed().as_secs_f64());
    stats.describe_scene(&scene);
    stats.width = scene.film.width;
    stats.height = scene.film.height;

    let image = match args.method {
        Method::Reference => render_reference(&scene, &args, &mut stats)?,
        Method::Splat => render_splat(&scene, &args, &mut stats)?,
    };

    let t = Instant::now();
    let tone = ToneMap { background: scene.background, exposure: scene.film.exposure };
    image_io::write_image(&args.output, &image, tone)?;
    stats.stage_seconds.insert("write".into(), t.elapsed().as_secs_f64());
    stats.total_seconds = start.elapsed().as_secs_f64();
    stats.peak_memory_bytes = peak_memory_bytes();
    if let Some(path) = &args.stats {
        stats.write(path)?;
    }
    eprintln!(
        "kasumi: wrote {} ({}×{}, {} on {}, {} volumes, {:.2} s)",
        args.output.display(),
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
    if args.method == Method::Reference && (args.occlusion.is_some() || args.merge.is_some()) {
        bail!("--occlusion and --merge change the splat method only: use them with --method splat");
    }
    if args.method == Method::Splat && (args.spp.is_some() || args.step.is_some()) {
        bail!("--spp and --step set the reference renderer's quality: use them with --method reference");
    }
    Ok(())
}

/// Refuses outputs that cannot be written or would overwrite the scene, a grid it reads or
/// each other, once the scene file (which names the grids) is read and before it is built.
fn check_outputs(args: &Args, scene_file: &SceneFile) -> Result<()> {
    let inputs = paths::scene_inputs(&args.scene, scene_file);
    let outputs: Vec<_> =
        std::iter::once(("-o", args.output.as_path())).chain(args.stats.as_deref().map(|p| ("--stats", p))).collect();
    paths::check_outputs(&paths::named(&inputs), &outputs)
}

fn render_reference(scene: &Scene, args: &Args, stats: &mut Stats) -> Result<Image> {
    let defaults = ReferenceSettings::default();
    let settings = ReferenceSettings {
        spp: args.spp.unwrap_or(defaults.spp),
        step: args.step.unwrap_or(defaults.step),
        ..defaults
    };
    stats.adapter = cpu_adapter();
    let t = Instant::now();
    let bar = Bar::new("reference");
    let image = reference::render(scene, &settings, &bar);
    bar.finish();
    stats.stage_seconds.insert("reference".into(), t.elapsed().as_secs_f64());
    image.with_context(|| format!("{}: the reference render failed", args.scene.display()))
}

fn render_splat(scene: &Scene, args: &Args, stats: &mut Stats) -> Result<Image> {
    let mut settings = if args.paper_mode { SplatSettings::paper() } else { SplatSettings::default() };
    if let Some(q) = args.quality {
        let chosen = q.settings();
        // The level's detail, shadow resolution and culling; --paper-mode's ordering and blending stay.
        settings = SplatSettings {
            light: LightPassSettings { mode: settings.light.mode, ..chosen.light },
            compositing: settings.compositing,
            ..chosen
        };
        let p = q.point();
        eprintln!(
            "kasumi: quality {} (adds at most {}% relL2 on the sweep scenes): LOD bias {} px, {} shadow texels per cell, occlusion culling {}",
            q.name(),
            100.0 * q.budget(),
            p.bias,
            p.texels_per_cell,
            p.occlusion.map_or("off".to_string(), |e| format!("at ε = {e}"))
        );
    }
    if let Some(c) = args.occlusion {
        c.apply(&mut settings);
    }
    settings.merge = args.merge.map(MergeSettings::with_cells);
    let voxels = scene.voxel_count();
    if settings.merge.is_none() && voxels > LARGE_SCENE_VOXELS {
        eprintln!(
            "kasumi: {}: {:.0} M voxels at level 0 drawn one by one: this can take many minutes; `--merge 256` draws groups of many instances as one grid each, in seconds at a few % relL2 on the paper's cloud (docs/lod.md §5)",
            args.scene.display(),
            voxels as f64 / 1e6
        );
    }
    let context = || format!("{}: the splat render failed", args.scene.display());
    let t = Instant::now();
    let gpu = match args.backend {
        Some(Backend::Cpu) => None,
        Some(Backend::Gpu) => Some(
            kasumi_gpu::GpuContext::new(&kasumi_gpu::AdapterRequest::from_env())
                .context("no GPU adapter for --backend gpu; use --backend cpu (same image, CPU compositor)")?,
        ),
        None => match kasumi_gpu::GpuContext::new(&kasumi_gpu::AdapterRequest::from_env()) {
            Ok(gpu) => Some(gpu),
            Err(e) => {
                eprintln!("kasumi: warning: {e}; compositing on the CPU instead (same image)");
                None
            }
        },
    };
    let (image, times) = match gpu {
        None => {
            stats.backend = Backend::Cpu.name().into();
            stats.adapter = cpu_adapter();
            pipeline::render_splat(scene, &settings).with_context(context)?
        }
        Some(gpu) => {
            stats.backend = Backend::Gpu.name().into();
            stats.adapter = gpu.adapter_name();
            let mut renderer = kasumi_gpu::HeadlessRenderer::new(gpu);
            stats.stage_seconds.insert("gpu_setup".into(), t.elapsed().as_secs_f64());
            // The same stages as the CPU path, with the wgpu compositor at the end.
            let (view, stream, mut times) = pipeline::splat_stream(scene, &settings).with_context(context)?;
            let t = Instant::now();
            let image = renderer.render(&view, &stream, settings.compositing).with_context(context)?;
            times.composite = t.elapsed().as_secs_f64();
            (image, times)
        }
    };
    stats.stage_seconds.insert("light_pass".into(), times.light_pass);
    stats.stage_seconds.insert("view_pass".into(), times.view_pass);
    stats.stage_seconds.insert("composite".into(), times.composite);
    Ok(image)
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
        use kasumi_core::pipeline::Quality;
        assert_eq!(super::parse_quality("Medium"), Ok(Quality::Medium));
        assert_eq!(super::parse_quality("0.05"), Ok(Quality::Low));
        assert_eq!(super::parse_quality("0.01"), Ok(Quality::High));
        assert!(super::parse_quality("0.0001").unwrap_err().contains("high"));
        assert!(super::parse_quality("fast").unwrap_err().contains("is not low"));
        assert_eq!(super::parse_occlusion("OFF"), Ok(super::Culling(None)));
        assert_eq!(super::parse_occlusion("0.01"), Ok(super::Culling(Some(0.01))));
        assert!(super::parse_occlusion("1").unwrap_err().contains("(0, 1)"));
    }
}

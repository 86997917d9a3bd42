//! `kasumi study SCENE…`: speed against accuracy, measured on the user's own scene and charted.
//!
//! ## The trade-off study (the default)
//!
//! For each scene it renders a converged reference ([`ReferenceSettings::default`], the
//! settings the reference's convergence test accepts) — over the whole film for small scenes,
//! or on the fixed tiles of `kasumi table` for large ones (above [`TILED_ABOVE_WORK`] voxels ×
//! pixels, or whenever `--reference-tiles N` is given), which the chart's subtitle says — and
//! then measures every point against it:
//!
//! - the splat method over its knobs: the `--quality` levels, the level-of-detail bias, the
//!   shadow texels per cell, occlusion culling off, light levels that follow the view,
//!   the paper's look, and `--merge` cells where
//!   the scene has groups of instances that merge;
//! - the reference at coarser settings (fewer rays per pixel, longer steps), so both methods
//!   are curves of error against time;
//! - Mitsuba 3 through `kasumi export` and `tools/mitsuba_render.py` at a few samples per pixel
//!   when `python3 -c "import mitsuba"` works and the scene is one Mitsuba can express (else a
//!   line says why it is skipped and how to install it).
//!
//! Each point's wall and CPU seconds cover the render alone. Errors are relL2 (linear RGB),
//! relL2 after 4×4 blocks and mean FLIP over the scene's background at its exposure. The
//! process's peak memory is reset before each point (`/proc/self/clear_refs`) so it is the
//! point's own. It writes `DIR/<scene>/points.csv`, `points.json`, `chart.svg`, `chart.png`
//! (error against time, log–log, the Pareto front drawn and labelled), `report.md` and, per
//! point, a thumbnail and an error map in `points/`.
//!
//! ## Stability maps (`--sweep PARAM=FROM..TO[:STEPS]`)
//!
//! One scene parameter ([`kasumi_core::variation::Param`]) is moved over a range; at each value
//! the converged reference, the splat method at its defaults and the coarsest reference point
//! are rendered, and the chart plots each method's error against the value with the 3% goal
//! drawn. The report gives where each method crosses 3%, and `worst.png` shows the splat,
//! the reference and the error map side by side at the splat's worst value.
//!
//! ## Popping (`--orbit FRAMES`)
//!
//! The camera orbits the target about the vertical axis in FRAMES steps. For each frame the
//! splat image `s` and the reference `r` are rendered; the popping of frame t is
//! `‖(s_t − s_{t−1}) − (r_t − r_{t−1})‖₂ / ‖r_t‖₂`: how much more the splat image changes
//! from one frame to the next than the true image does (level switches, sort flips, buffer
//! snapping).
//!
//! `--suite` runs the documented suite of docs/ACCURACY.md into `--out`.

mod chart;
mod point;
mod suite;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail, ensure};
use glam::{Quat, Vec3, Vec4};
use kasumi_core::Image;
use kasumi_core::NoProgress;
use kasumi_core::Scene;
use kasumi_core::io::image_io::{self, ToneMap};
use kasumi_core::light_pass::{BufferResolution, LightPassSettings};
use kasumi_core::lod::{LightLevels, LodSettings};
use kasumi_core::merge::{MergeSettings, merge_instances};
use kasumi_core::metrics::{self, FlipSettings};
use kasumi_core::pipeline::{Quality, SplatSettings};
use kasumi_core::reference::{self, ReferenceSettings};
use kasumi_core::refine::RefineSettings;
use kasumi_core::variation::{self, Param};

use super::compositing::{self, Backend};
use super::progress::Bar;
use super::render::parse_size;
use super::stats::cpu_seconds;
use super::tiles::{covered_rect, emitter_tiles, strip, tiles};
use super::{Subcommand, subcommand};
use chart::{Chart, Marker, Series};
use kasumi_gpu::Compositor;
use point::Point;

/// Speed against accuracy on your own scenes: charts of error against time, stability maps
/// and popping over an orbit (docs/ACCURACY.md).
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// Scene files (RON), or built-in test scenes as `core:NAME` (e.g. `core:point_light`;
    /// `core:list` lists them).
    #[arg(required_unless_present = "suite")]
    pub scenes: Vec<String>,
    /// Folder to write into; each scene gets a subfolder.
    #[arg(long, default_value = "study")]
    pub out: PathBuf,
    /// Stop starting new points after this many seconds per scene, counted after the converged
    /// reference (which always runs); the report lists what was skipped.
    #[arg(long, value_name = "SECONDS")]
    pub budget: Option<f64>,
    /// Compare on N × N fixed reference tiles (as `kasumi table`) instead of the whole film.
    #[arg(long, value_name = "N")]
    pub reference_tiles: Option<u32>,
    /// Film size WxH, overriding the scene's.
    #[arg(long, value_parser = parse_size)]
    pub size: Option<[u32; 2]>,
    /// A stability map instead of the trade-off study: `PARAM=FROM..TO[:STEPS]`, e.g.
    /// `tau=0.01..8:8`; PARAM is one of tau, density_scale, light_angle, footprint,
    /// point_light, lights, overlap, camera_distance.
    #[arg(long, value_parser = parse_sweep, value_name = "PARAM=FROM..TO[:STEPS]")]
    pub sweep: Option<Sweep>,
    /// Popping over an orbit of this many frames instead of the trade-off study.
    #[arg(long, value_name = "FRAMES")]
    pub orbit: Option<u32>,
    /// Run the whole documented suite (docs/ACCURACY.md) into --out.
    #[arg(long, conflicts_with_all = ["sweep", "orbit"])]
    pub suite: bool,
    /// Fewer points (four splat settings, one coarse reference, Mitsuba at 16 spp).
    #[arg(long)]
    pub quick: bool,
    /// Where the splats are composited (default: wgpu when an adapter exists, else the CPU).
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
}

/// `--sweep PARAM=FROM..TO[:STEPS]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sweep {
    /// The parameter.
    pub param: Param,
    /// First value.
    pub from: f32,
    /// Last value.
    pub to: f32,
    /// Values, both ends included.
    pub steps: u32,
}

/// Parses `PARAM=FROM..TO[:STEPS]` (STEPS 2..=64, default 7).
pub fn parse_sweep(s: &str) -> Result<Sweep, String> {
    let (name, range) = s.split_once('=').ok_or_else(|| format!("{s:?} is not PARAM=FROM..TO[:STEPS]"))?;
    let param: Param = name.parse()?;
    let (range, steps) = match range.split_once(':') {
        Some((r, n)) => {
            (r, n.trim().parse::<u32>().map_err(|_| format!("{n:?} in {s:?} is not a whole number of steps"))?)
        }
        None => (range, 7),
    };
    if !(2..=64).contains(&steps) {
        return Err(format!("{steps} steps in {s:?}: use 2 to 64"));
    }
    let (a, b) = range.split_once("..").ok_or_else(|| format!("{range:?} in {s:?} is not FROM..TO"))?;
    let num = |v: &str| {
        v.trim().parse::<f32>().ok().filter(|x| x.is_finite()).ok_or_else(|| format!("{v:?} in {s:?} is not a number"))
    };
    Ok(Sweep { param, from: num(a)?, to: num(b)?, steps })
}

/// Above this many voxels × film pixels the reference runs on fixed tiles, not the film: the
/// converged reference costs roughly this product, and 10¹⁰ is minutes on two cores.
pub const TILED_ABOVE_WORK: f64 = 1e10;

/// Above this many level-0 voxels the trade-off study measures merged settings only, as
/// `kasumi render` advises for such scenes.
pub const LARGE_SCENE_VOXELS: usize = 20_000_000;

/// The `study` subcommand.
pub const SUBCOMMAND: Subcommand = subcommand!("study", Args, run);

fn run(args: Args) -> Result<()> {
    if args.scenes.iter().any(|s| s == "core:list") {
        for s in suite::CORE_SCENES {
            println!("core:{}", s.name);
        }
        return Ok(());
    }
    if let Some(0) = args.orbit {
        bail!("--orbit 0: give the number of frames, e.g. --orbit 60");
    }
    if let Some(b) = args.budget {
        ensure!(b.is_finite() && b > 0.0, "--budget {b}: give a number of seconds > 0");
    }
    if let Some(n) = args.reference_tiles {
        ensure!((1..=16).contains(&n), "--reference-tiles {n}: use 1 to 16 tiles per side");
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create the folder {}", args.out.display()))?;
    let mut compositor = compositing::compositor(args.backend, kasumi_core::compositor::DEFAULT_TILE)?;
    if args.suite {
        return suite::run(&args, &mut compositor);
    }
    for name in &args.scenes {
        let (label, mut scene) = load(name)?;
        if let Some([w, h]) = args.size {
            scene.film.width = w;
            scene.film.height = h;
        }
        let dir = args.out.join(folder_name(&label));
        let opts = Options { quick: args.quick, budget: args.budget, reference_tiles: args.reference_tiles };
        if let Some(sweep) = args.sweep {
            stability(&label, &scene, &sweep, &dir.join(format!("sweep-{}", sweep.param)), &opts, &mut compositor)?;
        } else if let Some(frames) = args.orbit {
            orbit(&label, &scene, frames, &dir.join("orbit"), &opts, &mut compositor)?;
        } else {
            trade_off(&label, &scene, &dir, &opts, &mut compositor)?;
        }
    }
    Ok(())
}

/// What a study run may spend and how it compares.
#[derive(Clone, Copy, Debug)]
pub struct Options {
    /// Fewer points.
    pub quick: bool,
    /// Seconds per scene after which no new point starts.
    pub budget: Option<f64>,
    /// Forced tiles per side.
    pub reference_tiles: Option<u32>,
}

/// A scene by file path or `core:NAME`, with its display name.
fn load(name: &str) -> Result<(String, Scene)> {
    if let Some(core) = name.strip_prefix("core:") {
        let build = suite::CORE_SCENES.iter().find(|s| s.name == core).map(|s| s.build).ok_or_else(|| {
            let names: Vec<&str> = suite::CORE_SCENES.iter().map(|s| s.name).collect();
            anyhow::anyhow!("core:{core} is not a built-in scene: one of {}", names.join(", "))
        })?;
        return Ok((name.to_owned(), build()));
    }
    let path = Path::new(name);
    let scene = kasumi_scenes::file::load(path)?;
    let stem = path.file_stem().map_or_else(|| name.to_owned(), |s| s.to_string_lossy().into_owned());
    Ok((stem, scene))
}

fn folder_name(label: &str) -> String {
    label.replace(':', "-")
}

/// Where the study compares: the whole film, or tiles laid out as in `kasumi table`.
#[derive(Clone, Debug)]
struct Region {
    /// `None`: the whole film.
    tiles: Option<Vec<[u32; 4]>>,
    /// The film's pixels that see the scene (its bounds' projection) over the tiles' pixels:
    /// the factor that turns the reference's time on the tiles into its time for the film, as
    /// `kasumi table` scales it (pixels outside the bounds cost the reference almost nothing).
    scale: f64,
}

impl Region {
    fn for_scene(scene: &Scene, forced: Option<u32>) -> Self {
        let work = scene.voxel_count() as f64 * f64::from(scene.film.width) * f64::from(scene.film.height);
        let n = match forced {
            Some(n) => n,
            None if work > TILED_ABOVE_WORK => 3,
            None => return Self { tiles: None, scale: 1.0 },
        };
        let film = [scene.film.width, scene.film.height];
        // `kasumi table`'s tile size: a converged reference of a large scene costs ~0.4 s a pixel.
        let size = 8.min(film[0]).min(film[1]);
        let rect = covered_rect(scene);
        let mut t = tiles(rect, n, size, film);
        t.extend(emitter_tiles(scene, n, size, film));
        let area = |r: &[u32; 4]| f64::from(r[2] - r[0]) * f64::from(r[3] - r[1]);
        let scale = area(&rect) / t.iter().map(area).sum::<f64>().max(1.0);
        Self { tiles: Some(t), scale }
    }

    fn describe(&self) -> String {
        match &self.tiles {
            None => "whole film".into(),
            Some(t) => format!(
                "{} tiles of {} px (reference times ×{:.0} to the film)",
                t.len(),
                t[0][2] - t[0][0],
                self.scale
            ),
        }
    }

    /// The compared pixels of a full-film image.
    fn cut(&self, image: &Image) -> Image {
        match &self.tiles {
            None => image.clone(),
            Some(t) => strip(image, t),
        }
    }

    fn reference(&self, scene: &Scene, settings: &ReferenceSettings, what: &str) -> Result<Image> {
        let mut bar = Bar::new(what);
        let image = match &self.tiles {
            None => reference::render(scene, settings, &bar),
            Some(t) => reference::render_tiles(scene, settings, t, &bar).map(|i| strip(&i, t)),
        };
        bar.finish();
        Ok(image?)
    }
}

/// One render to measure: a method at one setting.
enum Job {
    Splat(SplatSettings),
    Reference(ReferenceSettings),
    Mitsuba { spp: u32 },
}

/// A measured image, before the metrics.
struct Rendered {
    image: Image,
    wall: f64,
    cpu: Option<f64>,
    peak: Option<u64>,
    splats: Option<usize>,
}

/// The points of the trade-off study for `scene`: (method, label, job).
fn trade_off_jobs(scene: &Scene, quick: bool) -> Vec<(&'static str, String, Job)> {
    let d = SplatSettings::default();
    let mut jobs: Vec<(&'static str, String, Job)> = vec![("splat", "default".into(), Job::Splat(d))];
    let with_bias = |bias: f32| SplatSettings { lod: Some(LodSettings { bias, ..LodSettings::default() }), ..d };
    let with_texels = |texels_per_cell: f32| SplatSettings {
        light: LightPassSettings { resolution: BufferResolution::Auto { texels_per_cell }, ..d.light },
        ..d
    };
    let merges =
        |cells: u32| merge_instances(scene, &MergeSettings::with_cells(cells)).is_ok_and(|(_, stats)| stats.groups > 0);
    let merged = |cells: u32| SplatSettings { merge: Some(MergeSettings::with_cells(cells)), ..d };
    let follow = LodSettings { light_levels: LightLevels::FollowView, ..LodSettings::default() };
    if scene.voxel_count() > LARGE_SCENE_VOXELS && merges(64) {
        // Drawing every instance of such a scene takes many minutes a point (docs/lod.md §5):
        // the study measures what `kasumi render` advises for it, the merged grids.
        jobs.clear();
        for cells in [64, 128, 256, 512] {
            jobs.push(("splat", format!("merge={cells}"), Job::Splat(merged(cells))));
        }
        let low = SplatSettings { merge: Some(MergeSettings::with_cells(256)), ..Quality::Low.settings() };
        jobs.push(("splat", "merge=256,quality=low".into(), Job::Splat(low)));
        let follow_merged = SplatSettings { lod: Some(follow), ..merged(256) };
        jobs.push(("splat", "merge=256,light=follow-view".into(), Job::Splat(follow_merged)));
        jobs.push(("reference", "spp=1,step=1".into(), Job::Reference(coarse_reference(1, 1.0))));
        jobs.push(("reference", "spp=2,step=0.5".into(), Job::Reference(coarse_reference(2, 0.5))));
        return jobs;
    }
    let refine = |levels: Option<u32>| SplatSettings {
        refine: levels.map(|max_levels| RefineSettings {
            max_levels,
            max_thick_levels: max_levels,
            ..RefineSettings::default()
        }),
        ..d
    };
    if quick {
        jobs.push(("splat", "refine=off".into(), Job::Splat(refine(None))));
        jobs.push(("splat", "quality=low".into(), Job::Splat(Quality::Low.settings())));
        jobs.push(("splat", "bias=4".into(), Job::Splat(with_bias(4.0))));
        jobs.push(("reference", "spp=1,step=1".into(), Job::Reference(coarse_reference(1, 1.0))));
        jobs.push(("mitsuba", "spp=16".into(), Job::Mitsuba { spp: 16 }));
        return jobs;
    }
    for q in [Quality::Low, Quality::Medium] {
        jobs.push(("splat", format!("quality={}", q.name()), Job::Splat(q.settings())));
    }
    for bias in [0.25, 1.0, 2.0, 4.0, 8.0] {
        jobs.push(("splat", format!("bias={bias}"), Job::Splat(with_bias(bias))));
    }
    for t in [0.25, 0.5, 2.0] {
        jobs.push(("splat", format!("texels={t}"), Job::Splat(with_texels(t))));
    }
    jobs.push(("splat", "culling=off".into(), Job::Splat(SplatSettings { occlusion: None, ..d })));
    // Refinement below level 0: what it buys, and a second level.
    jobs.push(("splat", "refine=off".into(), Job::Splat(refine(None))));
    jobs.push(("splat", "refine=2".into(), Job::Splat(refine(Some(2)))));
    // Light levels that follow the view: no finer than it draws.
    jobs.push(("splat", "light=follow-view".into(), Job::Splat(SplatSettings { lod: Some(follow), ..d })));
    jobs.push(("splat", "paper".into(), Job::Splat(SplatSettings::paper())));
    if merges(64) {
        for cells in [64, 128, 256] {
            jobs.push(("splat", format!("merge={cells}"), Job::Splat(merged(cells))));
        }
    }
    for (spp, step) in [(1, 1.0), (1, 0.5), (2, 0.5), (2, 0.25), (3, 0.25)] {
        jobs.push(("reference", format!("spp={spp},step={step}"), Job::Reference(coarse_reference(spp, step))));
    }
    for spp in [16, 128, 1024] {
        jobs.push(("mitsuba", format!("spp={spp}"), Job::Mitsuba { spp }));
    }
    jobs
}

fn coarse_reference(spp: u32, step: f32) -> ReferenceSettings {
    ReferenceSettings { spp, step, ..ReferenceSettings::default() }
}

/// Resets the process's peak resident memory so the next `VmHWM` is the next render's own;
/// false where the kernel does not allow it.
fn reset_peak_memory() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// Renders `job` on `scene` and times it: the splat method and Mitsuba over the whole film
/// (their real cost), the reference only where `region` compares.
fn render(job: &Job, scene: &Scene, region: &Region, dir: &Path, compositor: &mut Compositor) -> Result<Rendered> {
    let reset = reset_peak_memory();
    let (t, cpu) = (Instant::now(), cpu_seconds());
    let (image, splats, own_cpu) = match job {
        Job::Splat(settings) => {
            let (image, _, drawn) = compositing::render(compositor, scene, settings, &NoProgress)?;
            let splats = drawn.splats;
            (image, Some(splats), true)
        }
        Job::Reference(settings) => {
            let image = match &region.tiles {
                None => reference::render(scene, settings, &NoProgress)?,
                Some(t) => reference::render_tiles(scene, settings, t, &NoProgress)?,
            };
            (image, None, true)
        }
        Job::Mitsuba { spp } => (mitsuba(scene, *spp, dir)?, None, false),
    };
    // The reference rendered only the tiles: its time for the film is the tiles' scaled up.
    let scale = if matches!(job, Job::Reference(_)) { region.scale } else { 1.0 };
    let wall = scale * t.elapsed().as_secs_f64();
    let cpu = if own_cpu { cpu.zip(cpu_seconds()).map(|(a, b)| scale * (b - a)) } else { None };
    let peak = if reset { super::stats::peak_memory_bytes() } else { None };
    Ok(Rendered { image, wall, cpu, peak, splats })
}

/// Why Mitsuba cannot run here, or `None` when it can.
fn mitsuba_unavailable() -> Option<String> {
    let script = mitsuba_script();
    if !script.is_file() {
        return Some(format!("{} is missing (it ships in kasumi's repository, tools/)", script.display()));
    }
    match Command::new("python3").args(["-c", "import mitsuba"]).output() {
        Ok(o) if o.status.success() => None,
        Ok(_) => Some("python3 cannot import mitsuba; install it with `python3 -m pip install mitsuba==3.9.1`".into()),
        Err(e) => {
            Some(format!("cannot run python3 ({e}); install Python 3 and `python3 -m pip install mitsuba==3.9.1`"))
        }
    }
}

fn mitsuba_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/mitsuba_render.py")
}

/// Mitsuba's image of `scene` at `spp` samples per pixel (black background, like kasumi's EXR).
fn mitsuba(scene: &Scene, spp: u32, dir: &Path) -> Result<Image> {
    let mdir = dir.join("mitsuba");
    std::fs::create_dir_all(&mdir)?;
    let xml = mdir.join("scene.xml");
    let options = kasumi_scenes::mitsuba::ExportOptions { spp, ..Default::default() };
    kasumi_scenes::mitsuba::export(scene, &xml, &options).context("exporting to Mitsuba")?;
    let exr = mdir.join(format!("spp{spp}.exr"));
    let out = Command::new("python3")
        .arg(mitsuba_script())
        .arg(&xml)
        .arg(&exr)
        .args(["--spp", &spp.to_string(), "--seed", "1"])
        .output()
        .context("running tools/mitsuba_render.py")?;
    if !out.status.success() {
        bail!("tools/mitsuba_render.py failed: {}", String::from_utf8_lossy(&out.stderr).trim());
    }
    Ok(image_io::read_image(&exr)?)
}

/// Why Mitsuba cannot compute this scene's model (the exporter's warnings), or `None`.
fn mitsuba_cannot_express(scene: &Scene, dir: &Path) -> Option<String> {
    let probe = dir.join("mitsuba").join("probe.xml");
    std::fs::create_dir_all(probe.parent()?).ok()?;
    match kasumi_scenes::mitsuba::export(scene, &probe, &Default::default()) {
        Ok(e) if e.warnings.is_empty() => None,
        Ok(e) => Some(format!("Mitsuba cannot compute this scene's model: {}", e.warnings.join("; "))),
        Err(e) => Some(format!("the scene does not export to Mitsuba: {e}")),
    }
}

/// What a point is measured against: the scene, the compared pixels, the converged reference
/// of those pixels, and the folder its pictures go to.
struct Against<'a> {
    scene: &'a Scene,
    region: &'a Region,
    reference: &'a Image,
    dir: &'a Path,
}

/// The metrics of a rendered point against the reference, and its pictures.
fn measure(
    name: &str,
    method: &str,
    label: &str,
    settings: String,
    r: &Rendered,
    against: &Against<'_>,
) -> Result<Point> {
    let Against { scene, region, reference, dir } = *against;
    let a = region.cut(&r.image);
    let faults = metrics::pixel_faults(&a, reference)?;
    let flip = FlipSettings { background: scene.background, exposure: scene.film.exposure, ..FlipSettings::default() };
    let file = label.replace([',', '=', ' ', '/'], "_");
    let thumbnail = format!("points/{method}-{file}.png");
    let error_map = format!("points/{method}-{file}-error.png");
    let tone = ToneMap::of(scene);
    image_io::write_png(&dir.join(&thumbnail), &thumbnail_of(&r.image), tone)?;
    image_io::write_png(&dir.join(&error_map), &error_image(&a, reference), ToneMap::default())?;
    Ok(Point {
        scene: name.to_owned(),
        method: method.to_owned(),
        label: label.to_owned(),
        settings,
        param: None,
        wall_seconds: r.wall,
        cpu_seconds: r.cpu,
        rel_l2: metrics::rel_l2(&a, reference)?,
        rel_l2_blocks: metrics::rel_l2_blocks(&a, reference, 4)?,
        flip: metrics::flip_mean(&a, reference, &flip)?,
        peak_memory_bytes: r.peak,
        splats: r.splats,
        faulty_pixels: faults.non_finite + faults.negative + faults.black_holes,
        on_front: false,
        thumbnail,
        error_map,
    })
}

/// The image box-filtered down to at most 240 pixels wide.
fn thumbnail_of(image: &Image) -> Image {
    let k = image.width().div_ceil(240).max(1);
    let (w, h) = (image.width().div_ceil(k), image.height().div_ceil(k));
    let mut out = Image::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let (mut s, mut n) = (Vec4::ZERO, 0.0);
            for yy in y * k..((y + 1) * k).min(image.height()) {
                for xx in x * k..((x + 1) * k).min(image.width()) {
                    s += image.get(xx, yy);
                    n += 1.0;
                }
            }
            out.set(x, y, s / n);
        }
    }
    out
}

/// `|a − r|` (RGB length) over the reference's brightest pixel, as a false colour from black
/// through red to yellow and white; 10% of the peak or more is white.
fn error_image(a: &Image, r: &Image) -> Image {
    let peak = r.pixels().iter().map(|p| p.truncate().length()).fold(0.0f32, f32::max).max(1e-12);
    let mut out = Image::new(a.width(), a.height());
    for (o, (p, q)) in out.pixels_mut().iter_mut().zip(a.pixels().iter().zip(r.pixels())) {
        let e = ((*p - *q).truncate().length() / peak / 0.1).clamp(0.0, 1.0);
        let e = if e.is_finite() { e } else { 1.0 };
        let c = Vec3::new((3.0 * e).min(1.0), (3.0 * e - 1.0).clamp(0.0, 1.0), (3.0 * e - 2.0).clamp(0.0, 1.0));
        // Linear values whose sRGB encoding is the ramp.
        *o = c.powf(2.2).extend(1.0);
    }
    out
}

/// The compositor's adapter without its details (`llvmpipe`, `cpu`), for chart subtitles.
fn short_adapter(compositor: &Compositor) -> String {
    let name = compositor.adapter();
    name.split(" (").next().unwrap_or(&name).to_owned()
}

/// A short description of the machine and its load for every report.
fn machine_line() -> String {
    let load =
        std::fs::read_to_string("/proc/loadavg").ok().and_then(|s| s.split_whitespace().next().map(str::to_owned));
    format!(
        "{} threads, load average {} at the start",
        rayon::current_num_threads(),
        load.unwrap_or_else(|| "unknown".into())
    )
}

fn command_line() -> String {
    let args: Vec<String> = std::env::args().skip(1).collect();
    format!("kasumi {}", args.join(" "))
}

fn today() -> String {
    Command::new("date")
        .arg("+%Y-%m-%d")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map_or_else(|| "unknown date".into(), |s| s.trim().to_owned())
}

/// Runs `jobs` on `scene` against `reference`, each point printed as it ends.
fn run_jobs(
    name: &str,
    jobs: Vec<(&'static str, String, Job)>,
    against: &Against<'_>,
    opts: &Options,
    started: Instant,
    compositor: &mut Compositor,
    skipped: &mut Vec<String>,
) -> Result<Vec<Point>> {
    let Against { scene, region, dir, .. } = *against;
    let mitsuba_reason = if region.tiles.is_some() {
        Some("Mitsuba renders the whole film, which takes hours for a scene this large".to_owned())
    } else {
        mitsuba_unavailable().or_else(|| mitsuba_cannot_express(scene, dir))
    };
    let total = jobs.len();
    let mut points = Vec::new();
    for (k, (method, label, job)) in jobs.into_iter().enumerate() {
        let tag = format!("{method} {label}");
        if let (Job::Mitsuba { .. }, Some(why)) = (&job, &mitsuba_reason) {
            eprintln!("kasumi study: {name} [{}/{total}] skipped {tag}: {why}", k + 1);
            skipped.push(format!("{tag}: {why}"));
            continue;
        }
        if let Some(b) = opts.budget.filter(|&b| started.elapsed().as_secs_f64() > b) {
            eprintln!("kasumi study: {name} [{}/{total}] skipped {tag}: over the {b} s budget", k + 1);
            skipped.push(format!("{tag}: over the {b} s budget"));
            continue;
        }
        let settings = match &job {
            Job::Splat(s) => serde_json::to_string(s)?,
            Job::Reference(s) => format!("{{\"spp\":{},\"step\":{}}}", s.spp, s.step),
            Job::Mitsuba { spp } => format!("{{\"spp\":{spp},\"max_depth\":2}}"),
        };
        let rendered = match render(&job, scene, region, dir, compositor) {
            Ok(r) => r,
            Err(e) if matches!(job, Job::Mitsuba { .. }) => {
                eprintln!("kasumi study: {name} [{}/{total}] skipped {tag}: {e:#}", k + 1);
                skipped.push(format!("{tag}: {e:#}"));
                continue;
            }
            Err(e) => return Err(e.context(format!("{name}: {tag}"))),
        };
        let p = measure(name, method, &label, settings, &rendered, against)?;
        eprintln!(
            "kasumi study: {name} [{}/{total}] {tag}: {:.3} s, relL2 {:.2}%, FLIP {:.4}{}",
            k + 1,
            p.wall_seconds,
            100.0 * p.rel_l2,
            p.flip,
            p.splats.map_or(String::new(), |s| format!(", {s} splats"))
        );
        points.push(p);
    }
    Ok(points)
}

/// The trade-off study of one scene into `dir`.
pub(super) fn trade_off(
    name: &str,
    scene: &Scene,
    dir: &Path,
    opts: &Options,
    compositor: &mut Compositor,
) -> Result<Vec<Point>> {
    scene.validate().with_context(|| format!("{name}: the scene is not valid"))?;
    std::fs::create_dir_all(dir.join("points")).with_context(|| format!("cannot create {}", dir.display()))?;
    let machine = machine_line();
    let region = Region::for_scene(scene, opts.reference_tiles);
    eprintln!("kasumi study: {name}: converged reference on the {}", region.describe());
    let t = Instant::now();
    let reference = region.reference(scene, &ReferenceSettings::default(), "converged reference")?;
    let reference_seconds = region.scale * t.elapsed().as_secs_f64();
    ensure!(
        reference.pixels().iter().any(|p| p.truncate().max_element() > 0.0),
        "{name}: the reference is black on the {}: nothing to compare (is the scene in view and lit?)",
        region.describe()
    );
    // The budget is for the points: the converged reference they are measured against always runs.
    let started = Instant::now();
    let mut skipped = Vec::new();
    let jobs = trade_off_jobs(scene, opts.quick);
    let against = Against { scene, region: &region, reference: &reference, dir };
    let mut points = run_jobs(name, jobs, &against, opts, started, compositor, &mut skipped)?;
    point::mark_front(&mut points);
    point::write_csv(&dir.join("points.csv"), &points)?;
    point::write_json(&dir.join("points.json"), &points)?;

    let series = |method: &str, marker, color| Series {
        name: method.to_owned(),
        points: points.iter().filter(|p| p.method == method).map(|p| (p.wall_seconds, 100.0 * p.rel_l2)).collect(),
        marker,
        line: method != "splat",
        color,
    };
    let chart = Chart {
        title: format!("{name}: error against time"),
        subtitle: format!(
            "{}×{}, reference on the {} ({:.1} s); {}, {}, {}",
            scene.film.width,
            scene.film.height,
            region.describe(),
            reference_seconds,
            short_adapter(compositor),
            machine,
            today()
        ),
        x_label: "wall seconds".into(),
        y_label: "relL2 against the converged reference (%)".into(),
        x_log: true,
        y_log: true,
        series: vec![
            series("splat", Marker::Circle, chart::SPLAT),
            series("reference", Marker::Triangle, chart::REFERENCE),
            series("mitsuba", Marker::Cross, chart::MITSUBA),
        ]
        .into_iter()
        .filter(|s| !s.points.is_empty())
        .collect(),
        bar: Some((3.0, "3% goal".into())),
        front: front_of(&points),
    };
    chart.write(&dir.join("chart"))?;
    std::fs::write(
        dir.join("report.md"),
        trade_off_report(name, scene, &points, &region, reference_seconds, &skipped, &machine),
    )
    .with_context(|| format!("cannot write {}", dir.join("report.md").display()))?;
    eprintln!("kasumi study: {name}: wrote {}", dir.join("chart.svg").display());
    Ok(points)
}

fn front_of(points: &[Point]) -> Vec<(f64, f64, String)> {
    let mut f: Vec<&Point> = points.iter().filter(|p| p.on_front).collect();
    f.sort_by(|a, b| a.wall_seconds.total_cmp(&b.wall_seconds));
    f.into_iter().map(|p| (p.wall_seconds, 100.0 * p.rel_l2, format!("{} {}", p.method, p.label))).collect()
}

fn trade_off_report(
    name: &str,
    scene: &Scene,
    points: &[Point],
    region: &Region,
    reference_seconds: f64,
    skipped: &[String],
    machine: &str,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Study of {name}\n");
    let _ = writeln!(
        s,
        "Measured {} on {machine}, with `{}`. Film {}×{}, {} voxels; errors against the converged reference \
         (ReferenceSettings::default: 4×4 rays a pixel, quarter-cell steps) on the {}, which took {reference_seconds:.1} s.\n",
        today(),
        command_line(),
        scene.film.width,
        scene.film.height,
        scene.voxel_count(),
        region.describe()
    );
    let p = kasumi_core::predict::predict(scene, SplatSettings::default().refine.as_ref());
    let terms: Vec<String> =
        p.terms.iter().map(|t| format!("{} {:.3} → {:.1}%", t.what, t.value, 100.0 * t.rel_l2)).collect();
    let _ = writeln!(
        s,
        "Predicted from the scene alone (`kasumi_core::predict`, conservative): {:.1}% relL2 at the default \
         settings ({}).\n",
        100.0 * p.rel_l2,
        if terms.is_empty() { "no failure regime".to_owned() } else { terms.join("; ") }
    );
    let _ = writeln!(s, "![error against time](chart.svg)\n");
    let _ = writeln!(s, "## The Pareto front\n");
    let _ = writeln!(s, "No other point is both faster and more accurate than these:\n");
    for p in points.iter().filter(|p| p.on_front) {
        let _ = writeln!(
            s,
            "- **{} {}**: {:.3} s, relL2 {:.2}%, FLIP {:.4}",
            p.method,
            p.label,
            p.wall_seconds,
            100.0 * p.rel_l2,
            p.flip
        );
    }
    let best_splat = points
        .iter()
        .filter(|p| p.method == "splat" && p.rel_l2 <= 0.03)
        .min_by(|a, b| a.wall_seconds.total_cmp(&b.wall_seconds));
    let _ = match best_splat {
        Some(p) => writeln!(
            s,
            "\nThe fastest splat setting within 3%: **{}** ({:.3} s, {:.2}%).",
            p.label,
            p.wall_seconds,
            100.0 * p.rel_l2
        ),
        None => writeln!(
            s,
            "\nNo splat setting is within 3% on this scene: see docs/ACCURACY.md for why a scene can be out of the method's reach."
        ),
    };
    let _ = writeln!(s, "\n## Every point\n");
    let _ = writeln!(
        s,
        "| front | method | setting | seconds | CPU s | relL2 | relL2 4×4 | FLIP | peak MiB | splats | faulty px | picture |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut sorted: Vec<&Point> = points.iter().collect();
    sorted.sort_by(|a, b| a.wall_seconds.total_cmp(&b.wall_seconds));
    for p in sorted {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.3} | {} | {:.2}% | {:.2}% | {:.4} | {} | {} | {} | [image]({}) · [error]({}) |",
            if p.on_front { "★" } else { "" },
            p.method,
            p.label,
            p.wall_seconds,
            p.cpu_seconds.map_or("–".into(), |c| format!("{c:.2}")),
            100.0 * p.rel_l2,
            100.0 * p.rel_l2_blocks,
            p.flip,
            p.peak_memory_bytes.map_or("–".into(), |b| format!("{:.0}", b as f64 / (1 << 20) as f64)),
            p.splats.map_or("–".into(), |n| n.to_string()),
            p.faulty_pixels,
            p.thumbnail,
            p.error_map
        );
    }
    if !skipped.is_empty() {
        let _ = writeln!(s, "\n## Skipped\n");
        for k in skipped {
            let _ = writeln!(s, "- {k}");
        }
    }
    s
}

/// A stability map of one scene over `sweep` into `dir`; returns the points (with `param` set).
pub(super) fn stability(
    name: &str,
    scene: &Scene,
    sweep: &Sweep,
    dir: &Path,
    opts: &Options,
    compositor: &mut Compositor,
) -> Result<Vec<Point>> {
    std::fs::create_dir_all(dir.join("points")).with_context(|| format!("cannot create {}", dir.display()))?;
    let machine = machine_line();
    let started = Instant::now();
    let values = variation::values(sweep.param, sweep.from, sweep.to, sweep.steps);
    let mut points = Vec::new();
    let mut skipped = Vec::new();
    let mut worst: Option<(f64, Image, Image, Image)> = None;
    for (k, &v) in values.iter().enumerate() {
        if let Some(b) = opts.budget.filter(|&b| started.elapsed().as_secs_f64() > b) {
            skipped.push(format!("{} = {v}: over the {b} s budget", sweep.param));
            continue;
        }
        let s = sweep.param.apply(scene, v).with_context(|| format!("{name}: {} = {v}", sweep.param))?;
        s.validate().with_context(|| format!("{name}: {} = {v} makes an invalid scene", sweep.param))?;
        let region = Region::for_scene(&s, opts.reference_tiles);
        let reference = region.reference(&s, &ReferenceSettings::default(), "converged reference")?;
        if !reference.pixels().iter().any(|p| p.truncate().max_element() > 0.0) {
            eprintln!("kasumi study: {name}: {} = {v}: the reference is black; no error to measure", sweep.param);
            skipped.push(format!("{} = {v}: the reference is black", sweep.param));
            continue;
        }
        let jobs = vec![
            ("splat", "default".to_owned(), Job::Splat(SplatSettings::default())),
            ("reference", "spp=1,step=1".to_owned(), Job::Reference(coarse_reference(1, 1.0))),
        ];
        for (method, label, job) in jobs {
            let r = render(&job, &s, &region, dir, compositor)?;
            let settings = match &job {
                Job::Splat(x) => serde_json::to_string(x)?,
                _ => "{\"spp\":1,\"step\":1}".into(),
            };
            let against = Against { scene: &s, region: &region, reference: &reference, dir };
            let mut p = measure(name, method, &format!("{label}@{v}"), settings, &r, &against)?;
            p.param = Some(f64::from(v));
            eprintln!(
                "kasumi study: {name} [{}/{}] {} = {v}: {method} relL2 {:.2}% in {:.3} s",
                k + 1,
                values.len(),
                sweep.param,
                100.0 * p.rel_l2,
                p.wall_seconds
            );
            if method == "splat" && worst.as_ref().is_none_or(|w| p.rel_l2 > w.0) {
                let a = region.cut(&r.image);
                let e = error_image(&a, &reference);
                worst = Some((p.rel_l2, a, reference.clone(), e));
            }
            points.push(p);
        }
    }
    ensure!(!points.is_empty(), "{name}: no value of {} could be measured: {}", sweep.param, skipped.join("; "));
    point::write_csv(&dir.join("points.csv"), &points)?;
    point::write_json(&dir.join("points.json"), &points)?;
    let log_x = sweep.param.is_logarithmic() && values.iter().all(|&v| v > 0.0);
    let series = |method: &str, marker, color, legend: &str| Series {
        name: legend.to_owned(),
        points: points
            .iter()
            .filter(|p| p.method == method)
            .filter_map(|p| Some((p.param?, 100.0 * p.rel_l2)))
            .collect(),
        marker,
        line: true,
        color,
    };
    let chart = Chart {
        title: format!("{name}: error against {}", sweep.param),
        subtitle: format!("{}, {}, {}", short_adapter(compositor), machine, today()),
        x_label: sweep.param.axis_label().into(),
        y_label: "relL2 against the converged reference (%)".into(),
        x_log: log_x,
        y_log: true,
        series: vec![
            series("splat", Marker::Circle, chart::SPLAT, "splat (defaults)"),
            series("reference", Marker::Triangle, chart::REFERENCE, "reference, 1 ray a pixel, 1-cell steps"),
        ],
        bar: Some((3.0, "3% goal".into())),
        front: Vec::new(),
    };
    chart.write(&dir.join("chart"))?;
    if let Some((_, a, r, e)) = &worst {
        let tone = ToneMap::of(scene);
        image_io::write_png(&dir.join("worst.png"), &side_by_side(&[a, r, &tonemapped_as_linear(e, tone)]), tone)?;
    }
    let mut report = String::new();
    let _ = writeln!(report, "# {name}: stability over {}\n", sweep.param);
    let _ = writeln!(report, "Measured {} on {machine}, with `{}`.\n", today(), command_line());
    let _ = writeln!(report, "![error against {}](chart.svg)\n", sweep.param);
    for method in ["splat", "reference"] {
        let curve: Vec<(f64, f64)> =
            points.iter().filter(|p| p.method == method).filter_map(|p| Some((p.param?, p.rel_l2))).collect();
        let _ = match crossing(&curve, 0.03, log_x) {
            Some(x) => writeln!(report, "- {method}: crosses 3% at {} = {}", sweep.param, chart_number(x)),
            None if curve.iter().all(|p| p.1 <= 0.03) => writeln!(report, "- {method}: within 3% over the whole range"),
            None => writeln!(report, "- {method}: above 3% over the whole range"),
        };
    }
    let _ = writeln!(
        report,
        "\n`worst.png`: the splat image, the reference and the error map at the splat's worst value.\n"
    );
    let _ = writeln!(report, "| {} | method | relL2 | FLIP | seconds |\n|---|---|---|---|---|", sweep.param);
    for p in &points {
        let _ = writeln!(
            report,
            "| {} | {} | {:.2}% | {:.4} | {:.3} |",
            p.param.map_or("–".into(), chart_number),
            p.method,
            100.0 * p.rel_l2,
            p.flip,
            p.wall_seconds
        );
    }
    for k in &skipped {
        let _ = writeln!(report, "\nSkipped: {k}");
    }
    std::fs::write(dir.join("report.md"), report)?;
    eprintln!("kasumi study: {name}: wrote {}", dir.join("chart.svg").display());
    Ok(points)
}

fn chart_number(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:.2e}")
    } else {
        format!("{:.3}", v).trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// Where the piecewise-linear curve `(x, error)` (in x order) first crosses `level` from either
/// side, interpolating in log x when `log_x`; `None` when it never crosses.
fn crossing(curve: &[(f64, f64)], level: f64, log_x: bool) -> Option<f64> {
    let fx = |x: f64| if log_x { x.ln() } else { x };
    let ix = |x: f64| if log_x { x.exp() } else { x };
    curve.windows(2).find_map(|w| {
        let ((x0, e0), (x1, e1)) = (w[0], w[1]);
        if (e0 - level) * (e1 - level) <= 0.0 && e0 != e1 {
            let t = (level - e0) / (e1 - e0);
            Some(ix(fx(x0) + t * (fx(x1) - fx(x0))))
        } else {
            None
        }
    })
}

/// An image whose PNG encoding under `tone` shows `e`'s PNG colours (so an error map can sit
/// beside tone-mapped renders in one file).
fn tonemapped_as_linear(e: &Image, tone: ToneMap) -> Image {
    let mut out = e.clone();
    let k = 2f32.powf(-tone.exposure);
    for p in out.pixels_mut() {
        *p = (p.truncate() * k).extend(1.0);
    }
    out
}

/// Images of one height side by side with a 4-pixel transparent gap.
fn side_by_side(images: &[&Image]) -> Image {
    let h = images.iter().map(|i| i.height()).max().unwrap_or(1);
    let w: u32 = images.iter().map(|i| i.width() + 4).sum::<u32>().saturating_sub(4).max(1);
    let mut out = Image::new(w, h);
    let mut x0 = 0;
    for img in images {
        for y in 0..img.height() {
            for x in 0..img.width() {
                out.set(x0 + x, y, img.get(x, y));
            }
        }
        x0 += img.width() + 4;
    }
    out
}

/// Popping over an orbit of `frames` frames into `dir`.
pub(super) fn orbit(
    name: &str,
    scene: &Scene,
    frames: u32,
    dir: &Path,
    opts: &Options,
    compositor: &mut Compositor,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let machine = machine_line();
    let started = Instant::now();
    let settings = SplatSettings::default();
    let mut prev: Option<(Image, Image)> = None;
    let mut rows: Vec<(u32, f64, f64, Option<f64>)> = Vec::new();
    for f in 0..frames {
        if let Some(b) = opts.budget.filter(|&b| started.elapsed().as_secs_f64() > b) {
            eprintln!("kasumi study: {name}: orbit stopped after {f} frames: over the {b} s budget");
            break;
        }
        let s = orbit_frame(scene, f, frames);
        let region = Region::for_scene(&s, opts.reference_tiles);
        let reference = region.reference(&s, &ReferenceSettings::default(), "reference frame")?;
        let (image, _, _) = compositing::render(compositor, &s, &settings, &NoProgress)?;
        let a = region.cut(&image);
        let err = metrics::rel_l2(&a, &reference).unwrap_or(f64::NAN);
        let change =
            |x: &Image, y: &Image| -> Vec<Vec4> { x.pixels().iter().zip(y.pixels()).map(|(p, q)| *p - *q).collect() };
        let (pop, truth) = match &prev {
            Some((pa, pr)) if pa.width() == a.width() && pa.height() == a.height() => {
                let ds = change(&a, pa);
                let dr = change(&reference, pr);
                let d2: f64 = ds.iter().zip(&dr).map(|(x, y)| f64::from((*x - *y).truncate().length_squared())).sum();
                let r2: f64 = reference.pixels().iter().map(|p| f64::from(p.truncate().length_squared())).sum();
                let t2: f64 = dr.iter().map(|x| f64::from(x.truncate().length_squared())).sum();
                (Some((d2 / r2.max(1e-30)).sqrt()), (t2 / r2.max(1e-30)).sqrt())
            }
            _ => (None, 0.0),
        };
        eprintln!(
            "kasumi study: {name} orbit [{}/{frames}]: relL2 {:.2}%{}",
            f + 1,
            100.0 * err,
            pop.map_or(String::new(), |p| format!(", popping {:.2}%", 100.0 * p))
        );
        rows.push((f, err, truth, pop));
        prev = Some((a, reference));
    }
    let mut csv = String::from("frame,rel_l2,reference_change,popping\n");
    for (f, e, t, p) in &rows {
        let _ = writeln!(csv, "{f},{e},{t},{}", p.map_or(String::new(), |p| p.to_string()));
    }
    std::fs::write(dir.join("orbit.csv"), csv)?;
    let chart = Chart {
        title: format!("{name}: popping over a {frames}-frame orbit"),
        subtitle: format!("{}, {}, {}", short_adapter(compositor), machine, today()),
        x_label: "frame".into(),
        y_label: "% of the reference's norm".into(),
        x_log: false,
        y_log: false,
        series: vec![
            Series {
                name: "popping: splat change minus reference change".into(),
                points: rows.iter().filter_map(|r| Some((f64::from(r.0), 100.0 * r.3?))).collect(),
                marker: Marker::Circle,
                line: true,
                color: chart::SPLAT,
            },
            Series {
                name: "reference change".into(),
                points: rows.iter().skip(1).map(|r| (f64::from(r.0), 100.0 * r.2)).collect(),
                marker: Marker::Triangle,
                line: true,
                color: chart::REFERENCE,
            },
            Series {
                name: "splat relL2 per frame".into(),
                points: rows.iter().map(|r| (f64::from(r.0), 100.0 * r.1)).collect(),
                marker: Marker::Cross,
                line: true,
                color: chart::OTHER,
            },
        ],
        bar: None,
        front: Vec::new(),
    };
    chart.write(&dir.join("chart"))?;
    let pops: Vec<f64> = rows.iter().filter_map(|r| r.3).collect();
    let mut report = String::new();
    let _ = writeln!(report, "# {name}: popping over a {frames}-frame orbit\n");
    let _ = writeln!(report, "Measured {} on {machine}, with `{}`.\n", today(), command_line());
    let _ = writeln!(report, "![popping](chart.svg)\n");
    if !pops.is_empty() {
        let mean = pops.iter().sum::<f64>() / pops.len() as f64;
        let max = pops.iter().copied().fold(0.0, f64::max);
        let _ = writeln!(
            report,
            "Popping: mean {:.2}%, worst {:.2}% of the reference's norm per frame.",
            100.0 * mean,
            100.0 * max
        );
    }
    std::fs::write(dir.join("report.md"), report)?;
    eprintln!("kasumi study: {name}: wrote {}", dir.join("chart.svg").display());
    Ok(())
}

/// `scene` with the camera turned about the vertical axis through its target by `f / frames`
/// of a full turn.
fn orbit_frame(scene: &Scene, f: u32, frames: u32) -> Scene {
    let mut s = scene.clone();
    let angle = std::f32::consts::TAU * f as f32 / frames as f32;
    let c = &mut s.camera;
    c.position = c.target + Quat::from_axis_angle(c.up.normalize_or(Vec3::Y), angle) * (c.position - c.target);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweeps_parse_and_bad_ones_say_why() {
        let s = parse_sweep("tau=0.01..8:8").unwrap();
        assert_eq!(s, Sweep { param: Param::Tau, from: 0.01, to: 8.0, steps: 8 });
        assert_eq!(parse_sweep("light_angle=0..180").unwrap().steps, 7);
        assert!(parse_sweep("tau").unwrap_err().contains("PARAM=FROM..TO"));
        assert!(parse_sweep("nope=1..2").unwrap_err().contains("unknown parameter"));
        assert!(parse_sweep("tau=1..x").unwrap_err().contains("not a number"));
        assert!(parse_sweep("tau=1..2:1").unwrap_err().contains("2 to 64"));
    }

    #[test]
    fn crossings_interpolate() {
        let curve = [(1.0, 0.01), (2.0, 0.02), (3.0, 0.05)];
        assert!((crossing(&curve, 0.03, false).unwrap() - (2.0 + 1.0 / 3.0)).abs() < 1e-9);
        assert_eq!(crossing(&curve, 0.5, false), None);
        let log = [(0.1, 0.01), (10.0, 0.05)];
        assert!((crossing(&log, 0.03, true).unwrap() - 1.0).abs() < 1e-9);
    }
}

//! `kasumi table`: the seed paper's Table 1 — the cloud, lightning and explosion scenes at
//! 500×424 and 1600×1200, rendered with the splat method and with the reference ray marcher:
//! absolute times, the splat's error against the reference, and the speedup.
//!
//! ## What is measured
//!
//! - **Splat**: on the whole film, end to end by wall clock: [`pipeline::splat_stream`]
//!   (validation, level of detail, light pass, view pass) then the compositor — kasumi-gpu's
//!   [`kasumi_gpu::HeadlessRenderer`] (upload, draw, readback) when an adapter exists, else the
//!   CPU compositor with the reason printed (`--backend` forces one). Each stage is also
//!   timed. The voxel level is the automatic level of detail (the default) or one fixed level
//!   for every instance in both passes (`--level N`, for the size-ratio goal at the same
//!   level); the instances per level of the view pass are reported either way.
//! - **Reference**: [`reference::render_tiles`] at [`ReferenceSettings::default`] (the settings
//!   the reference's convergence test accepts; never coarsened here) on a *fixed set of tiles*,
//!   because a full converged reference of these scenes takes hours to days on two cores. The
//!   tiles: a `tiles × tiles` grid of `tile_size`-pixel squares centred in the cells of the
//!   same grid laid over the film rectangle covered by the projection of the scene's bounds
//!   (clamped to the film), plus, in scenes with non-absorbing emitters (the lightning bolt),
//!   `tiles` more centred on emitting volumes ([`emitter_tiles`]). Its time is scaled to the full image by the pixels of that
//!   rectangle: pixels outside it see no volume, and the reference skips them almost for free.
//! - **Error**: relL2 (linear HDR, RGB) and mean FLIP (sRGB over the scene's background at its
//!   exposure, 67 pixels per degree) of the splat image against the reference on exactly those
//!   tile pixels, laid side by side into one strip image for both.
//! - `--convergence` also renders the tiles at [`ReferenceSettings::refined`] (half the steps,
//!   twice the rays per pixel per axis) and reports the relL2 between the two references: the
//!   reference's own error bound on these scenes.
//!
//! ## Long runs
//!
//! `--scenes` and `--sizes` pick rows, and `--json FILE` *merges*: rows already in FILE are
//! kept unless this run measures the same scene, size and level again, and the Markdown is
//! written from all of them, so a long table can be run a row at a time. `--cache DIR` keeps
//! each row's reference tiles (an EXR of the tile strip and its timings, keyed by the scene,
//! quick mode, size and tiles): a rerun, or a row at another voxel level, reuses them instead
//! of rendering them again, and says so.
//!
//! `--quick` shrinks every generator of the scenes (a 25th of the cloud's particles, a 10th of
//! the explosion's, 8³ templates) so that the whole table runs in minutes; the numbers are then
//! of those reduced scenes and the table says so.

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail, ensure};
use glam::Vec3;
use kasumi_core::Scene;
use kasumi_core::io::image_io::{self, ToneMap};
use kasumi_core::metrics::{self, FlipSettings};
use kasumi_core::pipeline::{SplatSettings, StageTimes};
use kasumi_core::reference::{self, ReferenceSettings};
use kasumi_core::{Image, NoProgress};
use kasumi_scenes::file::{self, SceneFile};
use kasumi_scenes::generator::Generator;
use serde::{Deserialize, Serialize};

use super::compositing::{self, Backend};
use super::progress::Bar;
use super::render::{MergeArg, parse_size};
use super::row::RowSettings;
use super::stats::timed;
use super::tiles::{covered_rect, emitter_tiles, strip, tiles};
use super::{Subcommand, subcommand};

/// Reproduce the seed paper's Table 1: splat vs reference times and the splat's error.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// Folder holding the scene files NAME.ron.
    #[arg(long, default_value = "assets")]
    pub assets: PathBuf,
    /// Scenes to run, by file name without `.ron`.
    #[arg(long, value_delimiter = ',', default_value = "cloud,lightning,explosion")]
    pub scenes: Vec<String>,
    /// Image sizes WxH (the paper's two by default).
    #[arg(long, value_delimiter = ',', value_parser = parse_size, default_value = "500x424,1600x1200")]
    pub sizes: Vec<[u32; 2]>,
    /// Reduced scenes (fewer particles, 8³ templates) so the table runs in minutes.
    #[arg(long)]
    pub quick: bool,
    /// Reference tiles per side of the grid (tiles × tiles tiles).
    #[arg(long, default_value_t = 3)]
    pub tiles: u32,
    /// Side of a reference tile, pixels.
    #[arg(long, default_value_t = 8)]
    pub tile_size: u32,
    /// Also render the tiles at the refined reference settings and report the difference.
    #[arg(long)]
    pub convergence: bool,
    /// Write the table as Markdown to this file (it is always printed).
    #[arg(long, value_name = "TABLE.md")]
    pub markdown: Option<PathBuf>,
    /// Write every number as JSON to this file.
    #[arg(long, value_name = "TABLE.json")]
    pub json: Option<PathBuf>,
    /// Write each scene's splat image at the first size as NAME.png into this folder.
    #[arg(long, value_name = "DIR")]
    pub previews: Option<PathBuf>,
    /// Where the splats are composited (default: wgpu when an adapter exists, else the CPU).
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
    /// Voxel level, merging and culling.
    #[command(flatten)]
    pub row: RowSettings,
    /// Keep (and reuse) each row's reference tiles in this folder.
    #[arg(long, value_name = "DIR")]
    pub cache: Option<PathBuf>,
}

/// The `table` subcommand.
pub const SUBCOMMAND: Subcommand = subcommand!("table", Args, run);

/// One row: a scene at one size and voxel level.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Row {
    scene: String,
    quick: bool,
    width: u32,
    height: u32,
    /// `cpu` or `gpu`.
    backend: String,
    /// The compositing adapter (`cpu (N threads)` on the CPU).
    adapter: String,
    /// The fixed voxel level, or `None` for the automatic level of detail.
    level: Option<u32>,
    /// Instances per level in the view pass.
    instances_per_level: Vec<usize>,
    volumes: usize,
    /// Level-0 voxels the volumes place.
    voxels: usize,
    /// Splats the view pass drew.
    splats: usize,
    /// Occlusion culling's ε, `None` when off (rows before culling had none).
    #[serde(default)]
    occlusion_epsilon: Option<f32>,
    /// Instance merging's cells along the longest axis (`--merge`), `None` when off.
    #[serde(default)]
    merge_cells: Option<u32>,
    splat_seconds: f64,
    /// CPU seconds of the splat render, all threads.
    splat_cpu_seconds: Option<f64>,
    /// `composite` is the compositor's upload, draw and readback on the GPU.
    splat_stage_seconds: StageTimes,
    reference_tile_seconds: f64,
    /// CPU seconds of the reference tiles, all threads.
    reference_tile_cpu_seconds: Option<f64>,
    /// The reference tiles came from `--cache` (timed by the run that rendered them).
    reference_cached: bool,
    /// `[x0, y0, x1, y1]`, half-open.
    tiles: Vec<[u32; 4]>,
    /// Pixels of the film rectangle the scene's bounds project to.
    covered_pixels: u64,
    reference_seconds_scaled: f64,
    rel_l2: f64,
    flip_mean: f64,
    speedup: f64,
    /// relL2 between the default and the refined reference on the tiles (`--convergence`).
    reference_convergence_rel_l2: Option<f64>,
    /// Each tile's error, in the order of `tiles`: where the splat's error comes from.
    #[serde(default)]
    per_tile: Vec<TileError>,
}

/// The splat's error on one reference tile.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
struct TileError {
    /// `None` where the reference tile is black (the tile misses the volume).
    rel_l2: Option<f64>,
    /// Mean splat radiance over mean reference radiance (RGB summed): above 1 too bright;
    /// `None` where the reference tile is black.
    radiance_ratio: Option<f64>,
    /// Mean reference alpha (`1 − T`): low at the cloud's edges.
    reference_alpha: f64,
    /// Mean splat alpha.
    splat_alpha: f64,
}

/// What a row measures apart from its size ([`Row::variant`]); ordered by its fields, for the
/// size-ratio lines.
#[derive(PartialEq, Eq, PartialOrd, Ord)]
struct Variant<'a> {
    scene: &'a str,
    quick: bool,
    level: Option<u32>,
    /// Culling's ε as bits (an exact key).
    occlusion_bits: Option<u32>,
    merge_cells: Option<u32>,
}

impl Row {
    /// Rows with the same key measure the same thing; a later one replaces an earlier one.
    fn same_as(&self, other: &Row) -> bool {
        self.variant() == other.variant() && (self.width, self.height) == (other.width, other.height)
    }

    /// What a row measures apart from its size (scene, quick, level, culling's ε, merged
    /// cells): one variant at two sizes gives the size ratio.
    fn variant(&self) -> Variant<'_> {
        Variant {
            scene: &self.scene,
            quick: self.quick,
            level: self.level,
            occlusion_bits: self.occlusion_epsilon.map(f32::to_bits),
            merge_cells: self.merge_cells,
        }
    }
}

/// Everything a run measured, with how.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Report {
    threads: usize,
    reference_spp: u32,
    reference_step: f32,
    flip_pixels_per_degree: f32,
    rows: Vec<Row>,
}

/// The reference tiles of one row as `--cache` keeps them beside the strip's EXR.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct CachedTiles {
    tiles: Vec<[u32; 4]>,
    spp: u32,
    step: f32,
    seconds: f64,
    cpu_seconds: Option<f64>,
    convergence_rel_l2: Option<f64>,
}

fn run(args: Args) -> Result<()> {
    ensure!(args.tiles >= 1 && args.tile_size >= 1, "--tiles and --tile-size must be ≥ 1");
    ensure!(!args.sizes.is_empty() && !args.scenes.is_empty(), "give at least one scene and one size");
    for (flag, dir) in [("--previews", &args.previews), ("--cache", &args.cache)] {
        if let Some(dir) = dir {
            ensure!(dir.is_dir(), "{flag} {}: no such folder", dir.display());
        }
    }
    // The --json file is read too, but on purpose (rows are merged into it): not an input here.
    let scenes: Vec<PathBuf> = args.scenes.iter().map(|name| args.assets.join(format!("{name}.ron"))).collect();
    let mut previews: Vec<PathBuf> = match &args.previews {
        Some(dir) => args.scenes.iter().map(|name| dir.join(format!("{name}.png"))).collect(),
        None => Vec::new(),
    };
    // A scene listed twice rewrites its own preview, which is not a clash between outputs.
    previews.sort();
    previews.dedup();
    let inputs: Vec<_> = scenes.iter().map(|p| ("scene file", p.as_path())).collect();
    let outputs: Vec<_> = [("--markdown", &args.markdown), ("--json", &args.json)]
        .into_iter()
        .filter_map(|(flag, p)| Some((flag, p.as_deref()?)))
        .chain(previews.iter().map(|p| ("--previews image", p.as_path())))
        .collect();
    super::paths::check_outputs(&inputs, &outputs)?;
    let settings = ReferenceSettings::default();
    let mut report = match &args.json {
        Some(path) if path.exists() => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            serde_json::from_str(&text).with_context(|| {
                format!("{}: not a table of `kasumi table --json` (move it away to start a new one)", path.display())
            })?
        }
        _ => {
            Report { threads: 0, reference_spp: 0, reference_step: 0.0, flip_pixels_per_degree: 0.0, rows: Vec::new() }
        }
    };
    report.threads = rayon::current_num_threads();
    report.reference_spp = settings.spp;
    report.reference_step = settings.step;
    report.flip_pixels_per_degree = FlipSettings::default().pixels_per_degree;
    let mut compositor = compositing::compositor(args.backend, SplatSettings::default().tile)?;
    eprintln!("kasumi table: compositing on {} ({})", compositor.kind().name(), compositor.adapter());
    for name in &args.scenes {
        let path = args.assets.join(format!("{name}.ron"));
        let mut scene_file = file::read(&path)?;
        if args.quick {
            reduce(&mut scene_file);
        }
        let mut scene = scene_file.build_within(&path, file::default_memory_limit())?;
        for (k, &[w, h]) in args.sizes.iter().enumerate() {
            scene.film.width = w;
            scene.film.height = h;
            eprintln!(
                "kasumi table: {name} at {w}×{h}: {} volumes, {} voxels",
                scene.volumes.len(),
                scene.voxel_count()
            );
            let row_name = RowName { scene: name, quick: args.quick };
            let splat_settings = args.row.settings(&scene, MergeArg::Off);
            let (row, splat) = measure(row_name, &scene, &args, &settings, &splat_settings, &mut compositor)
                .with_context(|| format!("{name} at {w}×{h}"))?;
            if let (0, Some(dir)) = (k, &args.previews) {
                let tone = ToneMap::of(&scene);
                image_io::write_png(&dir.join(format!("{name}.png")), &splat, tone)?;
            }
            eprintln!("{}", markdown_row(&row));
            report.rows.retain(|r| !r.same_as(&row));
            report.rows.push(row);
            // Written after every row, so an interrupted run keeps what it measured.
            write_outputs(&args, &report)?;
        }
    }
    println!("{}", markdown(&report));
    Ok(())
}

fn write_outputs(args: &Args, report: &Report) -> Result<()> {
    if let Some(path) = &args.markdown {
        let table = markdown(report);
        image_io::write_atomic(path, |w| w.write_all(table.as_bytes()))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(report)?;
        image_io::write_atomic(path, |w| w.write_all(json.as_bytes()))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// The `--quick` scenes: every generator shrunk, the scene's framing and lights kept.
fn reduce(scene: &mut SceneFile) {
    for g in &mut scene.generators {
        match g {
            Generator::Cloud(p) => {
                p.particles = (p.particles / 25).max(1);
                p.template_resolution = p.template_resolution.min(8);
            }
            Generator::Explosion(p) => {
                p.particles = (p.particles / 10).max(1);
                p.template_resolution = p.template_resolution.min(8);
            }
            Generator::Lightning(_) => {}
        }
    }
}

/// Which scene a row measures.
#[derive(Clone, Copy)]
struct RowName<'a> {
    scene: &'a str,
    quick: bool,
}

fn measure(
    name: RowName<'_>,
    scene: &Scene,
    args: &Args,
    settings: &ReferenceSettings,
    splat_settings: &SplatSettings,
    compositor: &mut kasumi_gpu::Compositor,
) -> Result<(Row, Image)> {
    let (splat, splat_seconds, splat_cpu_seconds) =
        timed(|| compositing::render(compositor, scene, splat_settings, &NoProgress));
    let (splat, stages, drawn) = splat?;
    let splats = drawn.splats;
    eprintln!(
        "kasumi table: splat {splat_seconds:.2} s (light {:.2} + view {:.2} + composite {:.2}), {splats} splats",
        stages.light_pass, stages.view_pass, stages.composite
    );
    // The levels the view pass drew (all at level 0 without level of detail).
    let instances_per_level = if drawn.instances_per_level.is_empty() {
        vec![scene.volumes.len()]
    } else {
        drawn.instances_per_level.clone()
    };

    let film = [scene.film.width, scene.film.height];
    let rect = covered_rect(scene);
    let mut tiles = tiles(rect, args.tiles, args.tile_size, film);
    tiles.extend(emitter_tiles(scene, args.tiles, args.tile_size, film));
    let cache = args.cache.as_ref().map(|dir| {
        let stem = format!(
            "{}{}-{}x{}-{}x{}px",
            name.scene,
            if name.quick { "-quick" } else { "" },
            film[0],
            film[1],
            args.tiles,
            args.tile_size
        );
        (dir.join(format!("{stem}.exr")), dir.join(format!("{stem}.json")))
    });
    let cached = match &cache {
        Some((exr, json)) if exr.exists() && json.exists() => {
            let text = std::fs::read_to_string(json).with_context(|| format!("reading {}", json.display()))?;
            let c: CachedTiles =
                serde_json::from_str(&text).with_context(|| format!("{}: not a tile cache", json.display()))?;
            let current = c.tiles == tiles && (c.spp, c.step) == (settings.spp, settings.step);
            if current && (c.convergence_rel_l2.is_some() || !args.convergence) {
                eprintln!("kasumi table: reference tiles from {}", exr.display());
                Some((image_io::read_image(exr)?, c))
            } else {
                eprintln!("kasumi table: {} is for other tiles or settings; rendering again", json.display());
                None
            }
        }
        _ => None,
    };
    let reference_cached = cached.is_some();
    let (reference, c) = match cached {
        Some(hit) => hit,
        None => {
            let (reference, c) = reference_tiles(scene, settings, &tiles, args.convergence)?;
            if let Some((exr, json)) = &cache {
                image_io::write_exr(exr, &reference)?;
                let text = serde_json::to_string_pretty(&c)?;
                image_io::write_atomic(json, |w| w.write_all(text.as_bytes()))
                    .with_context(|| format!("writing {}", json.display()))?;
            }
            (reference, c)
        }
    };
    let tile_pixels: u64 = tiles.iter().map(|t| u64::from(t[2] - t[0]) * u64::from(t[3] - t[1])).sum();
    let covered_pixels = u64::from(rect[2] - rect[0]) * u64::from(rect[3] - rect[1]);
    let reference_seconds_scaled = c.seconds * covered_pixels as f64 / tile_pixels as f64;

    let a = strip(&splat, &tiles);
    if reference.pixels().iter().all(|p| p.truncate() == Vec3::ZERO) {
        bail!("{}: every reference tile is black; the tiles miss the scene (raise --tiles)", name.scene);
    }
    let flip = FlipSettings { background: scene.background, exposure: scene.film.exposure, ..FlipSettings::default() };
    let cmp = metrics::compare(&a, &reference, &flip)?;
    let per_tile = tile_errors(&a, &reference, &tiles);
    if let Some((exr, _)) = &cache {
        image_io::write_exr(&exr.with_extension(format!("splat-level-{}.exr", level_name(args.row.level))), &a)?;
    }
    let row = Row {
        scene: name.scene.to_owned(),
        quick: name.quick,
        width: film[0],
        height: film[1],
        backend: compositor.kind().name().to_owned(),
        adapter: compositor.adapter(),
        level: args.row.level,
        instances_per_level,
        volumes: scene.volumes.len(),
        voxels: scene.voxel_count(),
        splats,
        occlusion_epsilon: splat_settings.occlusion.map(|o| o.epsilon),
        // Only where something was merged (the explosion's temperature grids never are).
        merge_cells: splat_settings.merge.filter(|_| drawn.merge.groups > 0).map(|m| m.cells),
        splat_seconds,
        splat_cpu_seconds,
        splat_stage_seconds: stages,
        reference_tile_seconds: c.seconds,
        reference_tile_cpu_seconds: c.cpu_seconds,
        reference_cached,
        tiles,
        covered_pixels,
        reference_seconds_scaled,
        rel_l2: cmp.rel_l2,
        flip_mean: cmp.flip_mean,
        speedup: reference_seconds_scaled / splat_seconds,
        reference_convergence_rel_l2: c.convergence_rel_l2,
        per_tile,
    };
    Ok((row, splat))
}

/// The error of the splat strip `a` against the reference strip `r`, tile by tile.
fn tile_errors(a: &Image, r: &Image, tiles: &[[u32; 4]]) -> Vec<TileError> {
    let s = tiles[0][2] - tiles[0][0];
    let crop = |img: &Image, k: u32| strip(img, &[[k * s, 0, (k + 1) * s, s]]);
    let mean = |img: &Image| -> glam::DVec2 {
        let sum = img
            .pixels()
            .iter()
            .fold(glam::DVec2::ZERO, |acc, p| acc + glam::DVec2::new(f64::from(p.x + p.y + p.z), f64::from(p.w)));
        sum / img.pixels().len() as f64
    };
    (0..tiles.len() as u32)
        .map(|k| {
            let (ta, tr) = (crop(a, k), crop(r, k));
            let (ma, mr) = (mean(&ta), mean(&tr));
            TileError {
                rel_l2: metrics::rel_l2(&ta, &tr).ok(),
                radiance_ratio: (mr.x > 0.0).then(|| ma.x / mr.x),
                reference_alpha: mr.y,
                splat_alpha: ma.y,
            }
        })
        .collect()
}

/// The reference on `tiles` as one strip, timed, and with `convergence` its relL2 against the
/// refined settings.
fn reference_tiles(
    scene: &Scene,
    settings: &ReferenceSettings,
    tiles: &[[u32; 4]],
    convergence: bool,
) -> Result<(Image, CachedTiles)> {
    let mut bar = Bar::new("reference tiles");
    let (reference, seconds, cpu_seconds) = timed(|| reference::render_tiles(scene, settings, tiles, &bar));
    bar.finish();
    let reference = strip(&reference?, tiles);
    let convergence_rel_l2 = if convergence {
        let mut bar = Bar::new("refined reference tiles");
        let refined = reference::render_tiles(scene, &settings.refined(), tiles, &bar);
        bar.finish();
        Some(metrics::rel_l2(&reference, &strip(&refined?, tiles))?)
    } else {
        None
    };
    let c = CachedTiles {
        tiles: tiles.to_vec(),
        spp: settings.spp,
        step: settings.step,
        seconds,
        cpu_seconds,
        convergence_rel_l2,
    };
    Ok((reference, c))
}

fn level_name(level: Option<u32>) -> String {
    level.map_or_else(|| "auto".to_owned(), |l| l.to_string())
}

fn markdown_row(r: &Row) -> String {
    let cpu = |v: Option<f64>| v.map_or_else(String::new, |v| format!(", CPU {v:.1} s"));
    let conv = r.reference_convergence_rel_l2.map_or_else(|| "—".to_owned(), |v| format!("{:.2}%", 100.0 * v));
    let st = &r.splat_stage_seconds;
    let levels: Vec<String> = r.instances_per_level.iter().map(usize::to_string).collect();
    let culled = r.occlusion_epsilon.map_or_else(String::new, |e| format!(" (culled at ε {e})"));
    let merged = r.merge_cells.map_or_else(String::new, |c| format!(" (merged, {c} cells)"));
    let splats = format!("{}{culled}{merged}", r.splats);
    format!(
        "| {}{} | {}×{} | {} ({}) | {} | {} | {:.2} s{} (light {:.2} + view {:.2} + composite {:.2}) | {:.1} s{}{} on {} tiles → {:.0} s | {:.2}% | {:.3} | {:.0}× | {} |",
        r.scene,
        if r.quick { " (quick)" } else { "" },
        r.width,
        r.height,
        level_name(r.level),
        levels.join("/"),
        r.volumes,
        splats,
        r.splat_seconds,
        cpu(r.splat_cpu_seconds),
        st.light_pass,
        st.view_pass,
        st.composite,
        r.reference_tile_seconds,
        cpu(r.reference_tile_cpu_seconds),
        if r.reference_cached { ", cached" } else { "" },
        r.tiles.len(),
        r.reference_seconds_scaled,
        100.0 * r.rel_l2,
        r.flip_mean,
        r.speedup,
        conv
    )
}

fn markdown(report: &Report) -> String {
    let mut s = String::new();
    let adapters: std::collections::BTreeSet<String> =
        report.rows.iter().map(|r| format!("{} on {}", r.backend, r.adapter)).collect();
    s.push_str(&format!(
        "{} threads; compositing: {}; reference spp {}×{}, step {} cell; FLIP at {} px/°\n\n",
        report.threads,
        adapters.into_iter().collect::<Vec<_>>().join(", "),
        report.reference_spp,
        report.reference_spp,
        report.reference_step,
        report.flip_pixels_per_degree
    ));
    s.push_str(
        "| scene | size | voxel level (instances per level) | volumes | splats | splat, end to end | reference (tiles → scaled) | relL2 | FLIP | speedup | ref. convergence |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &report.rows {
        s.push_str(&markdown_row(r));
        s.push('\n');
    }
    // Time ratio between the largest and smallest size per scene and level: the paper's ≈ 1.01.
    let keys: std::collections::BTreeSet<Variant<'_>> = report.rows.iter().map(Row::variant).collect();
    for key in keys {
        let rows: Vec<&Row> = report.rows.iter().filter(|r| r.variant() == key).collect();
        let px = |r: &&Row| -> u64 { u64::from(r.width) * u64::from(r.height) };
        if let (Some(small), Some(large)) = (rows.iter().copied().min_by_key(px), rows.iter().copied().max_by_key(px))
            && px(&small) != px(&large)
        {
            let Variant { scene: name, quick, level, occlusion_bits: culling, merge_cells: merge } = key;
            s.push_str(&format!(
                "\n{name}{} at level {}{}{}: splat time {}×{} / {}×{} = {:.2}",
                if quick { " (quick)" } else { "" },
                level_name(level),
                merge.map_or_else(String::new, |c| format!(", merged {c} cells")),
                if culling.is_none() { ", no culling" } else { "" },
                large.width,
                large.height,
                small.width,
                small.height,
                large.splat_seconds / small.splat_seconds
            ));
        }
    }
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn black_tiles_have_no_error() {
        let mut reference = Image::new(8, 4);
        let mut splat = Image::new(8, 4);
        for y in 0..4 {
            for x in 0..4 {
                reference.set(x, y, glam::Vec4::new(1.0, 1.0, 1.0, 0.5));
                splat.set(x, y, glam::Vec4::new(1.1, 1.1, 1.1, 0.5));
            }
        }
        let e = tile_errors(&splat, &reference, &[[0, 0, 4, 4], [4, 0, 8, 4]]);
        assert!((e[0].rel_l2.unwrap() - 0.1).abs() < 1e-5 && (e[0].radiance_ratio.unwrap() - 1.1).abs() < 1e-5);
        assert_eq!((e[1].rel_l2, e[1].radiance_ratio), (None, None));
    }

    #[test]
    fn a_remeasured_row_replaces_the_old_one_only() {
        let text = r#"{"threads":2,"reference_spp":4,"reference_step":0.25,"flip_pixels_per_degree":67,"rows":[]}"#;
        let mut report: Report = serde_json::from_str(text).unwrap();
        let row = |level: Option<u32>, seconds: f64| Row {
            scene: "cloud".into(),
            quick: false,
            width: 500,
            height: 424,
            backend: "cpu".into(),
            adapter: "cpu".into(),
            level,
            instances_per_level: vec![1],
            volumes: 1,
            voxels: 1,
            splats: 1,
            occlusion_epsilon: None,
            merge_cells: None,
            splat_seconds: seconds,
            splat_cpu_seconds: None,
            splat_stage_seconds: StageTimes::default(),
            reference_tile_seconds: 1.0,
            reference_tile_cpu_seconds: None,
            reference_cached: false,
            tiles: vec![[0, 0, 1, 1]],
            covered_pixels: 1,
            reference_seconds_scaled: 1.0,
            rel_l2: 0.0,
            flip_mean: 0.0,
            speedup: 1.0,
            reference_convergence_rel_l2: None,
            per_tile: Vec::new(),
        };
        for r in [row(Some(1), 1.0), row(Some(2), 2.0), row(Some(1), 3.0)] {
            report.rows.retain(|old| !old.same_as(&r));
            report.rows.push(r);
        }
        let seconds: Vec<f64> = report.rows.iter().map(|r| r.splat_seconds).collect();
        assert_eq!(seconds, [2.0, 3.0]);
        let back: Report = serde_json::from_str(&serde_json::to_string(&report).unwrap()).unwrap();
        assert_eq!(back.rows.len(), 2);
    }
}

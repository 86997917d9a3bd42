//! `kasumi table`: the seed paper's Table 1 — the cloud, lightning and explosion scenes at
//! 500×424 and 1600×1200, rendered with the splat method and with the reference ray marcher:
//! absolute times, the splat's error against the reference, and the speedup.
//!
//! ## What is measured
//!
//! - **Splat**: [`pipeline::render_splat`] on the whole film, end to end (validation, light
//!   pass, view pass, CPU compositor), timed by wall clock.
//! - **Reference**: [`reference::render_tiles`] at [`ReferenceSettings::default`] (the settings
//!   the reference's convergence test accepts; never coarsened here) on a *fixed set of tiles*,
//!   because a full converged reference of these scenes takes hours to days on two cores. The
//!   tiles: a `tiles × tiles` grid of `tile_size`-pixel squares centred in the cells of the
//!   same grid laid over the film rectangle covered by the projection of the scene's bounds
//!   (clamped to the film). Its time is scaled to the full image by the pixels of that
//!   rectangle: pixels outside it see no volume, and the reference skips them almost for free.
//! - **Error**: relL2 (linear HDR, RGB) and mean FLIP (sRGB over the scene's background at its
//!   exposure, 67 pixels per degree) of the splat image against the reference on exactly those
//!   tile pixels, laid side by side into one strip image for both.
//! - `--convergence` also renders the tiles at [`ReferenceSettings::refined`] (half the steps,
//!   twice the rays per pixel per axis) and reports the relL2 between the two references: the
//!   reference's own error bound on these scenes.
//!
//! `--quick` shrinks every generator of the scenes (a 25th of the cloud's particles, a 10th of
//! the explosion's, 8³ templates) so that the whole table runs in minutes; the numbers are then
//! of those reduced scenes and the table says so.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail, ensure};
use glam::{Vec2, Vec3};
use kasumi_core::Scene;
use kasumi_core::image::Image;
use kasumi_core::io::image_io::{self, ToneMap};
use kasumi_core::metrics::{self, FlipSettings};
use kasumi_core::pipeline::{self, SplatSettings};
use kasumi_core::reference::{self, ReferenceSettings};
use kasumi_scenes::file::{self, SceneFile};
use kasumi_scenes::generator::Generator;
use serde::Serialize;

use super::progress::Bar;
use super::render::parse_size;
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
}

/// The `table` subcommand.
pub const SUBCOMMAND: Subcommand = subcommand!("table", Args, run);

/// One row: a scene at one size.
#[derive(Clone, Debug, Serialize)]
struct Row {
    scene: String,
    width: u32,
    height: u32,
    volumes: usize,
    voxels: usize,
    splat_seconds: f64,
    /// CPU seconds of the splat render, all threads.
    splat_cpu_seconds: Option<f64>,
    splat_stage_seconds: pipeline::StageTimes,
    reference_tile_seconds: f64,
    /// CPU seconds of the reference tiles, all threads.
    reference_tile_cpu_seconds: Option<f64>,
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
}

/// Everything a run measured, with how.
#[derive(Clone, Debug, Serialize)]
struct Report {
    quick: bool,
    threads: usize,
    reference_spp: u32,
    reference_step: f32,
    flip_pixels_per_degree: f32,
    rows: Vec<Row>,
}

fn run(args: Args) -> Result<()> {
    ensure!(args.tiles >= 1 && args.tile_size >= 1, "--tiles and --tile-size must be ≥ 1");
    ensure!(!args.sizes.is_empty() && !args.scenes.is_empty(), "give at least one scene and one size");
    for path in args.markdown.iter().chain(&args.json) {
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        ensure!(dir.is_dir(), "{}: the folder {} does not exist", path.display(), dir.display());
    }
    if let Some(dir) = &args.previews {
        ensure!(dir.is_dir(), "--previews {}: no such folder", dir.display());
    }
    let settings = ReferenceSettings::default();
    let mut report = Report {
        quick: args.quick,
        threads: rayon::current_num_threads(),
        reference_spp: settings.spp,
        reference_step: settings.step,
        flip_pixels_per_degree: FlipSettings::default().pixels_per_degree,
        rows: Vec::new(),
    };
    for name in &args.scenes {
        let path = args.assets.join(format!("{name}.ron"));
        let mut scene_file = file::read(&path)?;
        if args.quick {
            reduce(&mut scene_file);
        }
        let mut scene = scene_file.build(&path)?;
        for (k, &[w, h]) in args.sizes.iter().enumerate() {
            scene.film.width = w;
            scene.film.height = h;
            eprintln!(
                "kasumi table: {name} at {w}×{h}: {} volumes, {} voxels",
                scene.volumes.len(),
                scene.voxel_count()
            );
            let (row, splat) = measure(name, &scene, &args, &settings).with_context(|| format!("{name} at {w}×{h}"))?;
            if let (0, Some(dir)) = (k, &args.previews) {
                let tone = ToneMap { background: scene.background, exposure: scene.film.exposure };
                image_io::write_png(&dir.join(format!("{name}.png")), &splat, tone)?;
            }
            eprintln!("{}", markdown_row(&row));
            report.rows.push(row);
        }
    }
    let table = markdown(&report);
    println!("{table}");
    if let Some(path) = &args.markdown {
        image_io::write_atomic(path, |w| w.write_all(table.as_bytes()))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&report)?;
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

/// Film rectangle `[x0, y0, x1, y1]` covered by the projection of the corners of `scene`'s
/// bounds, clamped to the film; the whole film when a corner is behind the camera.
fn covered_rect(scene: &Scene) -> [u32; 4] {
    let view = scene.view();
    let (w, h) = (scene.film.width, scene.film.height);
    let b = scene.bounds();
    let mut lo = Vec2::splat(f32::INFINITY);
    let mut hi = Vec2::splat(f32::NEG_INFINITY);
    for i in 0..8 {
        let c = Vec3::new(
            if i & 1 == 0 { b.min.x } else { b.max.x },
            if i & 2 == 0 { b.min.y } else { b.max.y },
            if i & 4 == 0 { b.min.z } else { b.max.z },
        );
        match view.project(c) {
            Some((p, _)) => {
                lo = lo.min(p);
                hi = hi.max(p);
            }
            None => return [0, 0, w, h],
        }
    }
    let clamp = |v: f32, n: u32| v.clamp(0.0, n as f32) as u32;
    let r = [clamp(lo.x.floor(), w), clamp(lo.y.floor(), h), clamp(hi.x.ceil(), w), clamp(hi.y.ceil(), h)];
    if r[0] < r[2] && r[1] < r[3] { r } else { [0, 0, w, h] }
}

/// The fixed reference tiles: a `n × n` grid of `s`-pixel squares centred in the cells of the
/// same grid over `rect`, each clamped into the film.
fn tiles(rect: [u32; 4], n: u32, s: u32, film: [u32; 2]) -> Vec<[u32; 4]> {
    let [x0, y0, x1, y1] = rect.map(|v| v as f32);
    let s = s.min(film[0]).min(film[1]);
    let mut out = Vec::with_capacity((n * n) as usize);
    for j in 0..n {
        for i in 0..n {
            let cx = x0 + (x1 - x0) * (i as f32 + 0.5) / n as f32;
            let cy = y0 + (y1 - y0) * (j as f32 + 0.5) / n as f32;
            let tx = ((cx - 0.5 * s as f32).round().max(0.0) as u32).min(film[0] - s);
            let ty = ((cy - 0.5 * s as f32).round().max(0.0) as u32).min(film[1] - s);
            out.push([tx, ty, tx + s, ty + s]);
        }
    }
    out
}

/// The pixels of `tiles` of `image`, side by side in one strip (tiles of equal size).
fn strip(image: &Image, tiles: &[[u32; 4]]) -> Image {
    let s = tiles[0][2] - tiles[0][0];
    let mut out = Image::new(s * tiles.len() as u32, s);
    for (k, &[x0, y0, _, _]) in tiles.iter().enumerate() {
        for y in 0..s {
            for x in 0..s {
                out.set(k as u32 * s + x, y, image.get(x0 + x, y0 + y));
            }
        }
    }
    out
}

/// CPU seconds (user + system, all threads) this process has used, from `/proc/self/stat`
/// (Linux, at the usual 100 ticks a second); `None` elsewhere. Beside wall-clock times it shows
/// how much a loaded machine slowed a run down.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are the 14th and 15th.
    let rest = stat.rsplit_once(')')?.1;
    let mut fields = rest.split_whitespace().skip(11);
    let utime: f64 = fields.next()?.parse().ok()?;
    let stime: f64 = fields.next()?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

/// Wall-clock and CPU seconds of `f`.
fn timed<T>(f: impl FnOnce() -> T) -> (T, f64, Option<f64>) {
    let (t, cpu) = (Instant::now(), cpu_seconds());
    let out = f();
    let cpu = cpu.zip(cpu_seconds()).map(|(a, b)| b - a);
    (out, t.elapsed().as_secs_f64(), cpu)
}

fn measure(name: &str, scene: &Scene, args: &Args, settings: &ReferenceSettings) -> Result<(Row, Image)> {
    let (splat, splat_seconds, splat_cpu_seconds) = timed(|| pipeline::render_splat(scene, &SplatSettings::default()));
    let (splat, stages) = splat?;

    let film = [scene.film.width, scene.film.height];
    let rect = covered_rect(scene);
    let tiles = tiles(rect, args.tiles, args.tile_size, film);
    let bar = Bar::new("reference tiles");
    let (reference, reference_tile_seconds, reference_tile_cpu_seconds) =
        timed(|| reference::render_tiles(scene, settings, &tiles, &bar));
    bar.finish();
    let reference = strip(&reference?, &tiles);
    let tile_pixels: u64 = tiles.iter().map(|t| u64::from(t[2] - t[0]) * u64::from(t[3] - t[1])).sum();
    let covered_pixels = u64::from(rect[2] - rect[0]) * u64::from(rect[3] - rect[1]);
    let reference_seconds_scaled = reference_tile_seconds * covered_pixels as f64 / tile_pixels as f64;

    let a = strip(&splat, &tiles);
    if reference.pixels().iter().all(|p| p.truncate() == Vec3::ZERO) {
        bail!("{name}: every reference tile is black; the tiles miss the scene (raise --tiles)");
    }
    let flip = FlipSettings { background: scene.background, exposure: scene.film.exposure, ..FlipSettings::default() };
    let c = metrics::compare(&a, &reference, &flip)?;
    let reference_convergence_rel_l2 = if args.convergence {
        let bar = Bar::new("refined reference tiles");
        let refined = reference::render_tiles(scene, &settings.refined(), &tiles, &bar);
        bar.finish();
        Some(metrics::rel_l2(&reference, &strip(&refined?, &tiles))?)
    } else {
        None
    };
    let row = Row {
        scene: name.to_owned(),
        width: film[0],
        height: film[1],
        volumes: scene.volumes.len(),
        voxels: scene.voxel_count(),
        splat_seconds,
        splat_cpu_seconds,
        splat_stage_seconds: stages,
        reference_tile_seconds,
        reference_tile_cpu_seconds,
        tiles,
        covered_pixels,
        reference_seconds_scaled,
        rel_l2: c.rel_l2,
        flip_mean: c.flip_mean,
        speedup: reference_seconds_scaled / splat_seconds,
        reference_convergence_rel_l2,
    };
    Ok((row, splat))
}

fn markdown_row(r: &Row) -> String {
    let cpu = |v: Option<f64>| v.map_or_else(String::new, |v| format!(", CPU {v:.1} s"));
    let conv = r.reference_convergence_rel_l2.map_or_else(|| "—".to_owned(), |v| format!("{:.2}%", 100.0 * v));
    let st = &r.splat_stage_seconds;
    format!(
        "| {} | {}×{} | {} | {:.2} s{} (light {:.2} + view {:.2} + composite {:.2}) | {:.1} s{} on {} tiles → {:.0} s | {:.2}% | {:.3} | {:.0}× | {} |",
        r.scene,
        r.width,
        r.height,
        r.volumes,
        r.splat_seconds,
        cpu(r.splat_cpu_seconds),
        st.light_pass,
        st.view_pass,
        st.composite,
        r.reference_tile_seconds,
        cpu(r.reference_tile_cpu_seconds),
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
    s.push_str(&format!(
        "{} run, {} threads; reference spp {}×{}, step {} cell; FLIP at {} px/°\n\n",
        if report.quick { "Quick (reduced scenes)" } else { "Full" },
        report.threads,
        report.reference_spp,
        report.reference_spp,
        report.reference_step,
        report.flip_pixels_per_degree
    ));
    s.push_str(
        "| scene | size | volumes | splat, end to end | reference (tiles → scaled) | relL2 | FLIP | speedup | ref. convergence |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|---|\n");
    for r in &report.rows {
        s.push_str(&markdown_row(r));
        s.push('\n');
    }
    // Time ratio between the largest and smallest size per scene: the paper's ≈ 1.01.
    for name in report.rows.iter().map(|r| &r.scene).collect::<std::collections::BTreeSet<_>>() {
        let rows: Vec<&Row> = report.rows.iter().filter(|r| &r.scene == name).collect();
        let px = |r: &&Row| -> u64 { u64::from(r.width) * u64::from(r.height) };
        if let (Some(small), Some(large)) = (rows.iter().copied().min_by_key(px), rows.iter().copied().max_by_key(px))
            && px(&small) != px(&large)
        {
            s.push_str(&format!(
                "\n{name}: splat time {}×{} / {}×{} = {:.2}",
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

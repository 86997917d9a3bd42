//! `kasumi bench`: the splat pipeline's speed on a scene file, for the benchmarks of
//! docs/benchmarks.md: every Cloud generator's particle count swept (`--particles
//! 10000,100000,1000000`: scaling), the camera orbited about its target (`--views 12`: time
//! against the viewpoint), at the automatic level of detail or one fixed voxel level
//! (`--level`), merged automatically as `kasumi render` merges unless `--merge` or `--level`
//! says otherwise (`--merge off`: instance by instance), on the GPU compositor when an adapter exists (the same choice as
//! `kasumi table`). A count whose estimated memory is above 80% of the machine's is refused
//! before it is rendered. Each frame is timed end to end and per stage (light pass, view pass,
//! composite = upload + draw + readback on the GPU) with the voxels the chosen levels place,
//! the splats drawn and the process's peak resident memory so far (`VmHWM`: monotone, so run
//! one particle count per invocation to get each one's own peak).
//!
//! Errors against the reference are not measured here (a reference of these scenes takes
//! hours); `kasumi table` measures them on its fixed tiles, at the same levels.

use std::io::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail, ensure};
use glam::{Quat, Vec3};
use kasumi_core::NoProgress;
use kasumi_core::pipeline::{self, SplatSettings};
use kasumi_scenes::file::{self, bytes_text};
use kasumi_scenes::generator::Generator;
use serde::Serialize;

use super::compositing;
use super::compositing::Backend;
use super::render::{MergeArg, parse_size};
use super::row::RowSettings;
use super::stats::peak_memory_bytes;
use super::{Subcommand, subcommand};

/// Time the splat pipeline over particle counts and an orbit of views.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// Scene file (RON).
    #[arg(long, default_value = "assets/cloud.ron")]
    pub scene: PathBuf,
    /// Particle counts for every Cloud generator, one run each (default: the file's).
    #[arg(long, value_delimiter = ',')]
    pub particles: Vec<u32>,
    /// Template resolution for every Cloud generator (default: the file's).
    #[arg(long)]
    pub template_resolution: Option<u32>,
    /// Image size WxH (default: the file's film).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<[u32; 2]>,
    /// Views on a horizontal circle about the camera's target (1: the file's camera only).
    #[arg(long, default_value_t = 1)]
    pub views: u32,
    /// Voxel level, merging and culling (as `kasumi table`).
    #[command(flatten)]
    pub row: RowSettings,
    /// Where the splats are composited (default: wgpu when an adapter exists, else the CPU).
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
    /// Write every frame's numbers as JSON to this file.
    #[arg(long, value_name = "BENCH.json")]
    pub json: Option<PathBuf>,
}

/// The `bench` subcommand.
pub const SUBCOMMAND: Subcommand = subcommand!("bench", Args, run);

/// One timed frame.
#[derive(Clone, Debug, Serialize)]
struct Frame {
    particles: Option<u32>,
    view: u32,
    azimuth_deg: f32,
    width: u32,
    height: u32,
    backend: String,
    adapter: String,
    level: Option<u32>,
    volumes: usize,
    /// Voxels the volumes place at level 0.
    voxels: usize,
    /// Voxels the volumes place at the levels drawn (the view pass's levels, after merging).
    drawn_level_voxels: usize,
    splats: usize,
    seconds: f64,
    light_pass: f64,
    view_pass: f64,
    composite: f64,
    /// Scene data (grids and volume records), bytes.
    scene_bytes: usize,
    /// Peak resident memory of the process so far, bytes.
    peak_memory_bytes: Option<u64>,
}

fn run(args: Args) -> Result<()> {
    ensure!(args.views >= 1, "--views must be ≥ 1");
    let outputs: Vec<_> = args.json.as_deref().map(|p| ("--json", p)).into_iter().collect();
    super::paths::check_outputs(&[("--scene", &args.scene)], &outputs)?;
    let mut compositor = compositing::compositor(args.backend, SplatSettings::default().tile)?;
    // As `kasumi render`: merged automatically unless a fixed level is asked for.
    let default_merge = if args.row.level.is_some() { MergeArg::Off } else { MergeArg::Auto };
    let counts: Vec<Option<u32>> =
        if args.particles.is_empty() { vec![None] } else { args.particles.iter().copied().map(Some).collect() };
    let mut frames = Vec::new();
    println!(
        "| particles | view | azimuth | level | voxels (level 0) | voxels (drawn levels) | splats | light (s) | view (s) | composite (s) | total (s) | peak RSS (MiB) | B per drawn-level voxel |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for count in counts {
        let mut scene_file = file::read(&args.scene)?;
        for g in &mut scene_file.generators {
            if let Generator::Cloud(p) = g {
                p.particles = count.unwrap_or(p.particles);
                p.template_resolution = args.template_resolution.unwrap_or(p.template_resolution);
            }
        }
        let mut scene = scene_file.build_within(&args.scene, file::default_memory_limit())?;
        if let Some([w, h]) = args.size {
            (scene.film.width, scene.film.height) = (w, h);
        }
        let settings = args.row.settings(&scene, default_merge);
        let voxels = pipeline::drawn_voxel_estimate(&scene, &settings);
        let needed = super::render::splat_memory_needed(&scene, &settings, voxels, compositor.gpu_renderer().is_some());
        if let Some(limit) = file::default_memory_limit()
            && needed > limit
        {
            bail!(
                "{}{}: the render needs an estimated {} of memory, above {} (80% of this machine's memory); bench fewer --particles, or draw them coarser (--level 3, --merge 256)",
                args.scene.display(),
                count.map_or_else(String::new, |n| format!(" with {n} particles")),
                bytes_text(needed),
                bytes_text(limit)
            );
        }
        let camera = scene.camera;
        let memory = kasumi_scenes::cloud::Memory::of(&scene);
        for k in 0..args.views {
            let azimuth = 360.0 * k as f32 / args.views as f32;
            let turn = Quat::from_axis_angle(camera.up.normalize_or(Vec3::Y), azimuth.to_radians());
            scene.camera.position = camera.target + turn * (camera.position - camera.target);
            let t = Instant::now();
            let (_, stages, drawn) = compositing::render(&mut compositor, &scene, &settings, &NoProgress)?;
            let seconds = t.elapsed().as_secs_f64();
            let (splats, drawn_level_voxels) = (drawn.splats, drawn.drawn_voxels);
            let f = Frame {
                particles: count,
                view: k,
                azimuth_deg: azimuth,
                width: scene.film.width,
                height: scene.film.height,
                backend: compositor.kind().name().to_owned(),
                adapter: compositor.adapter(),
                level: args.row.level,
                volumes: scene.volumes.len(),
                voxels: scene.voxel_count(),
                drawn_level_voxels,
                splats,
                seconds,
                light_pass: stages.light_pass,
                view_pass: stages.view_pass,
                composite: stages.composite,
                scene_bytes: memory.total_bytes(),
                peak_memory_bytes: peak_memory_bytes(),
            };
            let mib = f.peak_memory_bytes.map_or(f64::NAN, |b| b as f64 / 1048576.0);
            let per_voxel = f.peak_memory_bytes.map_or(f64::NAN, |b| b as f64 / f.drawn_level_voxels as f64);
            println!(
                "| {} | {k} | {azimuth:.0}° | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {mib:.0} | {per_voxel:.1} |",
                f.volumes,
                args.row.level.map_or_else(|| "auto".to_owned(), |l| l.to_string()),
                f.voxels,
                f.drawn_level_voxels,
                f.splats,
                f.light_pass,
                f.view_pass,
                f.composite,
                f.seconds
            );
            frames.push(f);
        }
    }
    if args.views > 1 {
        let times: Vec<f64> = frames.iter().map(|f| f.seconds).collect();
        let (lo, hi) = times.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &t| (lo.min(t), hi.max(t)));
        println!("\norbit of {} views: max/min frame time {:.2} ({hi:.2} s / {lo:.2} s)", args.views, hi / lo);
    }
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&frames)?;
        kasumi_core::io::image_io::write_atomic(path, |w| w.write_all(json.as_bytes()))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

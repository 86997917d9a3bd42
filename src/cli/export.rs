//! `kasumi export SCENE --mitsuba OUT.xml`: writes a Mitsuba 3 scene file and the `.vol` grids
//! it refers to beside it (named after OUT's stem), for checking a look against an independent
//! path tracer (`python3 tools/mitsuba_render.py OUT.xml OUT.exr --spp N --seed S`).
//!
//! Mitsuba's `volpath` at `max_depth = 2` computes kasumi's model for phase media, directional
//! and point lights and a black background. What it cannot express — Phong voxels, emission,
//! ambient, attenuation curves, a background — is printed as a warning (and kept as a comment
//! in the XML), never dropped silently; overlapping volumes are baked into one grid with the
//! resampling error stated. The paper look (`render --paper-mode`) is a render option, not part
//! of the scene: Mitsuba always computes the physical model. See docs/VALIDATION.md.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow};
use kasumi_scenes::mitsuba::{self, ExportOptions};

use super::{Subcommand, paths, subcommand};

/// Export a scene file to another renderer's format (Mitsuba 3).
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// Scene file (RON, see docs/scene-format.md).
    pub scene: PathBuf,
    /// Mitsuba 3 scene file to write; the .vol grids go beside it.
    #[arg(long, value_name = "OUT.xml")]
    pub mitsuba: PathBuf,
    /// Samples per pixel written into the Mitsuba sampler (the render script can override it).
    #[arg(long, default_value_t = ExportOptions::default().spp)]
    pub spp: u32,
    /// volpath's max_depth: 2 is single scattering, kasumi's model; more adds multiple
    /// scattering, which kasumi does not compute.
    #[arg(long, default_value_t = ExportOptions::default().max_depth)]
    pub max_depth: u32,
    /// Largest grid, in cells, that overlapping volumes may be baked into.
    #[arg(long, default_value_t = ExportOptions::default().max_baked_cells)]
    pub max_baked_cells: u64,
}

fn run(args: Args) -> Result<()> {
    let scene_file = kasumi_scenes::file::read(&args.scene)?;
    let inputs = paths::scene_inputs(&args.scene, &scene_file);
    let xml = ("--mitsuba", args.mitsuba.as_path());
    paths::check_outputs(&paths::named(&inputs), &[xml])?;
    let scene = scene_file.build_within(&args.scene, kasumi_scenes::file::default_memory_limit())?;
    let options = ExportOptions { spp: args.spp, max_depth: args.max_depth, max_baked_cells: args.max_baked_cells };
    let context = || format!("exporting {} to {}", args.scene.display(), args.mitsuba.display());
    // Built first and written after a second check: the grid files' names, beside OUT.xml,
    // are known only once the export is built, and they must not overwrite the scene's grids.
    let stem = args.mitsuba.file_stem().and_then(|s| s.to_str()).unwrap_or("scene");
    let export = mitsuba::build(&scene, stem, &options).with_context(context)?;
    let dir = args.mitsuba.parent().unwrap_or(Path::new(""));
    let grids: Vec<PathBuf> = export.grids.iter().map(|(name, _)| dir.join(name)).collect();
    let outputs: Vec<_> =
        std::iter::once(xml).chain(grids.iter().map(|p| ("grid file beside --mitsuba", p.as_path()))).collect();
    paths::check_outputs(&paths::named(&inputs), &outputs)
        .map_err(|e| anyhow!("{e} (the grid files are named after the --mitsuba file: give it another name)"))?;
    export.write(&args.mitsuba).with_context(context)?;
    for w in &export.warnings {
        eprintln!("kasumi: warning: {w}");
    }
    println!(
        "wrote {} and {} grid file(s) beside it{}",
        args.mitsuba.display(),
        export.grids.len(),
        if export.warnings.is_empty() { String::new() } else { format!(" ({} warning(s))", export.warnings.len()) }
    );
    Ok(())
}

/// `kasumi export`.
pub const SUBCOMMAND: Subcommand = subcommand!("export", Args, run);

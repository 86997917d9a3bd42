//! `kasumi view [SCENE]` (and `kasumi` alone): the interactive viewer of `kasumi-viewer`.

use std::path::PathBuf;

use anyhow::Result;
use kasumi_viewer::ViewerOptions;

use super::render::parse_size;
use super::{Subcommand, subcommand};

/// Open the interactive viewer (the embedded default scene without SCENE).
#[derive(Clone, Debug, Default, clap::Args)]
pub struct Args {
    /// Scene file to open.
    pub scene: Option<PathBuf>,
    /// Print median frame times of a scripted orbit and light sweep instead (no window).
    #[arg(long)]
    pub bench: bool,
    /// Size of the 3D view for --bench, WxH.
    #[arg(long, value_parser = parse_size)]
    pub bench_size: Option<[u32; 2]>,
    /// Save the first complete frame's 3D view to this PNG and close.
    #[arg(long, value_name = "PNG")]
    pub screenshot: Option<PathBuf>,
}

/// The `view` subcommand.
pub const SUBCOMMAND: Subcommand = subcommand!("view", Args, run);

/// Runs the viewer; it explains itself when there is no display.
pub fn run(args: Args) -> Result<()> {
    let defaults = ViewerOptions::default();
    kasumi_viewer::run(ViewerOptions {
        scene: args.scene,
        bench: args.bench,
        bench_size: args.bench_size.unwrap_or(defaults.bench_size),
        screenshot: args.screenshot,
        ..defaults
    })?;
    Ok(())
}

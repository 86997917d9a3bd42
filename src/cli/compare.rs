//! `kasumi compare A B`: the metrics of `kasumi_core::metrics` of test image A against
//! reference B: relL2 (optionally after k×k blocks), PSNR (peak = max of B) and FLIP mean (on
//! the documented tone map over a background, at a stated pixels-per-degree).
//!
//! EXR files compare exactly what the renderers computed (premultiplied, no background). PNG
//! files are decoded from sRGB to linear and already hold their background.

use std::path::PathBuf;

use anyhow::{Context, Result};
use glam::Vec3;
use kasumi_core::io::image_io;
use kasumi_core::metrics::{self, FlipSettings};
use serde::Serialize;

use super::{Subcommand, subcommand};

/// Compare a test image with a reference: relL2, PSNR and FLIP mean.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// Test image (.exr or .png).
    pub test: PathBuf,
    /// Reference image (.exr or .png).
    pub reference: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Also report relL2 after averaging k×k pixel blocks (against Monte Carlo noise).
    #[arg(long, value_name = "K")]
    pub blocks: Option<u32>,
    /// FLIP: background composited under both images, linear RGB `r,g,b`.
    #[arg(long, value_parser = parse_rgb, default_value = "0,0,0")]
    pub background: Vec3,
    /// FLIP: exposure of the tone map, stops.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub exposure: f32,
    /// FLIP: pixels per degree of visual angle.
    #[arg(long, default_value_t = 67.0)]
    pub ppd: f32,
}

/// The `compare` subcommand.
pub const SUBCOMMAND: Subcommand = subcommand!("compare", Args, run);

/// What `--json` prints.
#[derive(Serialize)]
struct Report {
    test: String,
    reference: String,
    width: u32,
    height: u32,
    rel_l2: f64,
    rel_l2_blocks: Option<(u32, f64)>,
    /// `null` when the images are identical (infinite PSNR).
    psnr_db: Option<f64>,
    flip_mean: f64,
    flip_background: [f32; 3],
    flip_exposure: f32,
    flip_pixels_per_degree: f32,
}

fn parse_rgb(s: &str) -> Result<Vec3, String> {
    let v: Vec<f32> =
        s.split(',').map(|c| c.trim().parse::<f32>()).collect::<Result<_, _>>().map_err(|e| e.to_string())?;
    match v[..] {
        [r, g, b] if v.iter().all(|c| c.is_finite() && *c >= 0.0) => Ok(Vec3::new(r, g, b)),
        _ => Err(format!("{s:?} must be three finite values ≥ 0, e.g. 0.3,0.45,0.7")),
    }
}

fn run(args: Args) -> Result<()> {
    let a = image_io::read_image(&args.test)?;
    let r = image_io::read_image(&args.reference)?;
    let flip = FlipSettings { background: args.background, exposure: args.exposure, pixels_per_degree: args.ppd };
    let what = || format!("cannot compare {} with {}", args.test.display(), args.reference.display());
    let c = metrics::compare(&a, &r, &flip).with_context(what)?;
    let blocks = match args.blocks {
        Some(k) => Some((k, metrics::rel_l2_blocks(&a, &r, k).with_context(what)?)),
        None => None,
    };
    if args.json {
        let report = Report {
            test: args.test.display().to_string(),
            reference: args.reference.display().to_string(),
            width: r.width(),
            height: r.height(),
            rel_l2: c.rel_l2,
            rel_l2_blocks: blocks,
            psnr_db: c.psnr_db.is_finite().then_some(c.psnr_db),
            flip_mean: c.flip_mean,
            flip_background: args.background.to_array(),
            flip_exposure: args.exposure,
            flip_pixels_per_degree: args.ppd,
        };
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("relL2      {:.6} ({:.3}%)", c.rel_l2, 100.0 * c.rel_l2);
        if let Some((k, e)) = blocks {
            println!("relL2 {k}×{k}  {e:.6} ({:.3}%)", 100.0 * e);
        }
        println!("PSNR       {:.2} dB (peak = max of the reference)", c.psnr_db);
        println!(
            "FLIP mean  {:.6} (over background {}, exposure {}, {} px/deg)",
            c.flip_mean, args.background, args.exposure, args.ppd
        );
    }
    Ok(())
}

//! `kasumi compare A B`: the metrics of `kasumi_core::metrics` of test image A against
//! reference B: relL2 (optionally after k×k blocks), PSNR (peak = max of B) and FLIP mean (on
//! the documented tone map over a background, at a stated pixels-per-degree).
//!
//! EXR files compare exactly what the renderers computed (premultiplied, no background). PNG
//! files are decoded from sRGB to linear and already hold their background.

use std::path::PathBuf;

use anyhow::{Context, Result, ensure};
use glam::Vec3;
use kasumi_core::io::image_io::{self, ImageFormat};
use kasumi_core::metrics::{self, FlipSettings};
use serde::Serialize;

use super::{Subcommand, subcommand};

/// Compare a test image with a reference: relL2, PSNR and FLIP mean.
///
/// Exit status: 0 when the images were compared (and relL2 is within --fail-above); 1 on an
/// error (an unreadable image, different sizes, --blocks larger than the image); 2 on a usage
/// error (an unknown option or a bad value); 3 when relL2 is above --fail-above (the metrics
/// are printed first).
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// Test image (.exr or .png).
    pub test: PathBuf,
    /// Reference image (.exr or .png).
    pub reference: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Also report relL2 after averaging k×k pixel blocks (against Monte Carlo noise); K in
    /// 1..=the image's smaller side.
    #[arg(long, value_name = "K", value_parser = parse_blocks)]
    pub blocks: Option<u32>,
    /// FLIP: background composited under both images, linear RGB `r,g,b`.
    #[arg(long, value_parser = parse_rgb, default_value = "0,0,0")]
    pub background: Vec3,
    /// FLIP: exposure of the tone map, stops (finite).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true, value_parser = parse_exposure)]
    pub exposure: f32,
    /// FLIP: pixels per degree of visual angle (finite, > 0).
    #[arg(long, default_value_t = 67.0, allow_negative_numbers = true, value_parser = parse_ppd)]
    pub ppd: f32,
    /// Exit with status 3 when relL2 is above this (e.g. 0.01 for 1%), after printing the
    /// metrics: for scripts and CI.
    #[arg(long, value_name = "RELL2", allow_negative_numbers = true, value_parser = parse_threshold)]
    pub fail_above: Option<f64>,
}

/// `--fail-above`: relL2 was above the threshold. Not a failure of the command but its verdict,
/// so `main` exits with [`AboveThreshold::EXIT_CODE`] rather than the status of errors.
#[derive(Debug)]
pub struct AboveThreshold {
    /// The measured relL2.
    pub rel_l2: f64,
    /// The `--fail-above` threshold.
    pub limit: f64,
}

impl AboveThreshold {
    /// The process's exit status (documented in `kasumi compare --help` and docs/cli.md).
    pub const EXIT_CODE: u8 = 3;
}

impl std::fmt::Display for AboveThreshold {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "relL2 {:.6} is above --fail-above {}", self.rel_l2, self.limit)
    }
}

impl std::error::Error for AboveThreshold {}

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

fn parse_blocks(s: &str) -> Result<u32, String> {
    match s.trim().parse::<u32>() {
        Ok(k) if k >= 1 => Ok(k),
        _ => Err("must be a whole number of pixels ≥ 1 (at most the image's smaller side), e.g. 4".into()),
    }
}

fn parse_exposure(s: &str) -> Result<f32, String> {
    match s.trim().parse::<f32>() {
        Ok(e) if e.is_finite() => Ok(e),
        _ => Err("must be a finite number of stops, e.g. 0 or -1.5".into()),
    }
}

fn parse_ppd(s: &str) -> Result<f32, String> {
    match s.trim().parse::<f32>() {
        Ok(p) if p.is_finite() && p > 0.0 => Ok(p),
        _ => Err("must be a finite number of pixels per degree > 0, e.g. 67".into()),
    }
}

fn parse_threshold(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(t) if t.is_finite() && t >= 0.0 => Ok(t),
        _ => Err("must be a finite relL2 ≥ 0, e.g. 0.01 for 1%".into()),
    }
}

fn run(args: Args) -> Result<()> {
    let a = image_io::read_image(&args.test)?;
    let r = image_io::read_image(&args.reference)?;
    if let (Ok(fa), Ok(fr)) = (ImageFormat::from_path(&args.test), ImageFormat::from_path(&args.reference))
        && fa != fr
    {
        eprintln!(
            "kasumi: warning: comparing {} ({fa:?}) with {} ({fr:?}): a PNG is tone-mapped over the scene's background, an EXR is linear without it, so the metrics measure that difference too; compare two EXRs (or two PNGs)",
            args.test.display(),
            args.reference.display()
        );
    }
    if let Some(k) = args.blocks {
        let side = r.width().min(r.height());
        ensure!(
            k <= side,
            "--blocks {k} is larger than the images' smaller side ({}×{}): give K in 1..={side}",
            r.width(),
            r.height()
        );
    }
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
    match args.fail_above {
        // A NaN relL2 (NaN pixels in an EXR) is within no limit.
        Some(limit) if c.rel_l2.is_nan() || c.rel_l2 > limit => Err(AboveThreshold { rel_l2: c.rel_l2, limit }.into()),
        _ => Ok(()),
    }
}

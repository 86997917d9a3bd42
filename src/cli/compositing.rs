//! `--backend`: the compositor a subcommand draws with, chosen once for the run
//! ([`kasumi_gpu::Compositor`]), and the splat render every subcommand times the same way.

use std::time::Instant;

use anyhow::{Context, Result};
use clap::ValueEnum;
use kasumi_core::Scene;
use kasumi_core::compositor::CpuCompositor;
use kasumi_core::pipeline::{self, SplatSettings, StageTimes, StreamReport, StreamStats};
use kasumi_core::{Image, Progress};
use kasumi_gpu::Compositor;

/// Where the splat method composites.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Backend {
    /// The multithreaded CPU compositor.
    Cpu,
    /// wgpu (needs an adapter with FLOAT32_BLENDABLE).
    Gpu,
}

/// The compositor `--backend` asks for: the CPU one (tiles of `tile` pixels), the GPU one (an
/// error without an adapter), or without the flag [`Compositor::auto_tiled`]: the GPU one on a
/// hardware adapter, the faster of the two for each stream on a software rasteriser
/// (lavapipe), and the CPU one without an adapter, saying why on stderr (the image is the
/// same).
pub fn compositor(backend: Option<Backend>, tile: u32) -> Result<Compositor> {
    match backend {
        Some(Backend::Cpu) => Ok(Compositor::Cpu(CpuCompositor::new(tile))),
        Some(Backend::Gpu) => Compositor::gpu()
            .context("no GPU adapter for --backend gpu; use --backend cpu (same image, CPU compositor)"),
        None => {
            let (c, why) = Compositor::auto_tiled(tile);
            if let Some(e) = why {
                eprintln!("kasumi: warning: {e}; compositing on the CPU instead (same image)");
            }
            Ok(c)
        }
    }
}

/// The splat image of `scene` with `compositor`, the seconds of each stage (compositing
/// included) and what the stages drew; `progress` hears each stage start.
pub fn render(
    compositor: &mut Compositor,
    scene: &Scene,
    settings: &SplatSettings,
    progress: &dyn Progress,
) -> Result<(Image, StageTimes, StreamStats)> {
    let StreamReport { view, stream, mut times, stats } = pipeline::splat_stream_reporting(scene, settings, progress)?;
    let t = Instant::now();
    let image = compositor.render_reporting(&view, &stream, settings.compositing, progress)?;
    times.composite = t.elapsed().as_secs_f64();
    Ok((image, times, stats))
}

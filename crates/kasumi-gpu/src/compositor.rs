//! The one choice of compositor every caller makes: the CPU compositor of kasumi-core or the
//! headless wgpu renderer, behind one type, so `kasumi render`, `table`, `bench`, `study` and
//! the viewer pick, name and call it the same way.
//!
//! Where the only adapter is a software rasteriser (lavapipe: the same CPU cores as the CPU
//! compositor), [`Compositor::auto`] keeps both and sends each stream to the one
//! [`faster_for`] expects to be faster: the CPU compositor for many small splats, lavapipe for
//! fewer, larger ones. The images agree either way (the two are tested against each other).

use std::fmt;

use kasumi_core::compositor::{CpuCompositor, DEFAULT_TILE};
use kasumi_core::scene::View;
use kasumi_core::splat::{Compositing, SplatStream};
use kasumi_core::{Image, NoProgress, Progress};
use rayon::prelude::*;

use crate::{AdapterRequest, GpuContext, GpuError, HeadlessRenderer};

/// Where a splat stream is blended into an image.
pub enum Compositor {
    /// kasumi-core's multithreaded CPU compositor.
    Cpu(CpuCompositor),
    /// kasumi-gpu's headless renderer on its own device, read back into an [`Image`].
    Gpu(Box<HeadlessRenderer>),
    /// Both, on a software rasteriser: each stream goes to the one [`faster_for`] picks.
    Fastest {
        /// The CPU compositor.
        cpu: CpuCompositor,
        /// The renderer on the software adapter.
        gpu: Box<HeadlessRenderer>,
        /// Which of them drew the latest stream ([`CompositorKind::Cpu`] before the first).
        last: CompositorKind,
    },
}

/// Measured costs of the two compositors on a software rasteriser, seconds per splat and per
/// pixel of the splats' bounding rectangles, and lavapipe's fixed cost per frame (upload,
/// submission, readback). Fitted to eight streams by `cargo bench --bench crossover`
/// (docs/PERFORMANCE.md, "Which compositor"); what matters is where they cross, about 170
/// bounded pixels a splat.
const CPU_PER_SPLAT: f64 = 0.096e-6;
const CPU_PER_PIXEL: f64 = 26.0e-9;
const SOFTWARE_GPU_PER_FRAME: f64 = 0.30;
const SOFTWARE_GPU_PER_SPLAT: f64 = 2.38e-6;
const SOFTWARE_GPU_PER_PIXEL: f64 = 12.6e-9;

/// The compositor expected to draw `stream` faster when the GPU is a software rasteriser, from
/// its splats and the pixels of their bounding rectangles (computed in parallel, about 1% of a
/// composite).
#[must_use]
pub fn faster_for(view: &View, stream: &SplatStream) -> CompositorKind {
    let bases: Vec<_> = stream.bases.iter().map(|b| b.in_view(view)).collect();
    let pixels: u64 = stream
        .splats
        .par_iter()
        .map(|s| {
            bases[s.basis as usize]
                .pixel_bounds(view, s)
                .map_or(0, |[x0, y0, x1, y1]| u64::from(x1 - x0) * u64::from(y1 - y0))
        })
        .sum();
    let (n, p) = (stream.splats.len() as f64, pixels as f64);
    let cpu = CPU_PER_SPLAT * n + CPU_PER_PIXEL * p;
    let gpu = SOFTWARE_GPU_PER_FRAME + SOFTWARE_GPU_PER_SPLAT * n + SOFTWARE_GPU_PER_PIXEL * p;
    if gpu < cpu { CompositorKind::Gpu } else { CompositorKind::Cpu }
}

/// Which kind of compositor, for reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CompositorKind {
    /// [`Compositor::Cpu`].
    Cpu,
    /// [`Compositor::Gpu`].
    Gpu,
}

impl CompositorKind {
    /// `cpu` or `gpu`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Cpu => "cpu",
            Self::Gpu => "gpu",
        }
    }
}

impl Compositor {
    /// The CPU compositor with its default tiles.
    #[must_use]
    pub fn cpu() -> Self {
        Self::Cpu(CpuCompositor::default())
    }

    /// The GPU compositor on the adapter [`AdapterRequest::from_env`] picks (any with
    /// `FLOAT32_BLENDABLE`; `KASUMI_ADAPTER` names one), or why there is none.
    pub fn gpu() -> Result<Self, GpuError> {
        Ok(Self::Gpu(Box::new(HeadlessRenderer::new(GpuContext::new(&AdapterRequest::from_env())?))))
    }

    /// The GPU compositor when an adapter exists ([`Compositor::Fastest`] when it is a
    /// software rasteriser), else the CPU one and the reason (for the caller to print: the
    /// image is the same either way).
    #[must_use]
    pub fn auto() -> (Self, Option<GpuError>) {
        Self::auto_tiled(DEFAULT_TILE)
    }

    /// [`Compositor::auto`] with CPU tiles of `tile` pixels.
    #[must_use]
    pub fn auto_tiled(tile: u32) -> (Self, Option<GpuError>) {
        match GpuContext::new(&AdapterRequest::from_env()) {
            Ok(context) if crate::is_software_rasteriser(context.adapter_info()) => {
                let gpu = Box::new(HeadlessRenderer::new(context));
                (Self::Fastest { cpu: CpuCompositor::new(tile), gpu, last: CompositorKind::Cpu }, None)
            }
            Ok(context) => (Self::Gpu(Box::new(HeadlessRenderer::new(context))), None),
            Err(e) => (Self::Cpu(CpuCompositor::new(tile)), Some(e)),
        }
    }

    /// Blends `stream` (back to front, for `view`) into a new image: premultiplied radiance
    /// without the background, `alpha = 1 − T`.
    pub fn render(&mut self, view: &View, stream: &SplatStream, compositing: Compositing) -> Result<Image, GpuError> {
        self.render_reporting(view, stream, compositing, &NoProgress)
    }

    /// [`Self::render`], naming the stage (`composite`) to `progress` and, on the CPU,
    /// counting its rows of tiles.
    pub fn render_reporting(
        &mut self,
        view: &View,
        stream: &SplatStream,
        compositing: Compositing,
        progress: &dyn Progress,
    ) -> Result<Image, GpuError> {
        progress.stage("composite");
        let cpu = |c: &mut CpuCompositor| {
            let mut image = Image::new(view.width, view.height);
            c.composite_reporting(view, stream, compositing, &mut image, progress);
            image
        };
        match self {
            Self::Cpu(c) => Ok(cpu(c)),
            // The renderer makes its own image: a second one would double a large film's memory.
            Self::Gpu(r) => r.render(view, stream, compositing),
            Self::Fastest { cpu: c, gpu, last } => {
                *last = faster_for(view, stream);
                match last {
                    CompositorKind::Cpu => Ok(cpu(c)),
                    CompositorKind::Gpu => gpu.render(view, stream, compositing),
                }
            }
        }
    }

    /// [`Self::render`] into `image` (the CPU compositor reuses its pixels; it is resized to the
    /// view).
    pub fn render_into(
        &mut self,
        view: &View,
        stream: &SplatStream,
        compositing: Compositing,
        image: &mut Image,
    ) -> Result<(), GpuError> {
        match self {
            Self::Cpu(c) => c.composite(view, stream, compositing, image),
            Self::Gpu(r) => *image = r.render(view, stream, compositing)?,
            Self::Fastest { cpu, gpu, last } => {
                *last = faster_for(view, stream);
                match last {
                    CompositorKind::Cpu => cpu.composite(view, stream, compositing, image),
                    CompositorKind::Gpu => *image = gpu.render(view, stream, compositing)?,
                }
            }
        }
        Ok(())
    }

    /// Which kind this is ([`Compositor::Fastest`]: the one that drew the latest stream).
    #[must_use]
    pub fn kind(&self) -> CompositorKind {
        match self {
            Self::Cpu(_) => CompositorKind::Cpu,
            Self::Gpu(_) => CompositorKind::Gpu,
            Self::Fastest { last, .. } => *last,
        }
    }

    /// The GPU renderer, if this has one (it may not draw every stream: [`Self::kind`]).
    #[must_use]
    pub fn gpu_renderer(&self) -> Option<&HeadlessRenderer> {
        match self {
            Self::Cpu(_) => None,
            Self::Gpu(r) | Self::Fastest { gpu: r, .. } => Some(r),
        }
    }

    /// The adapter's name, or `cpu (N threads)`, of the compositor that drew the latest stream.
    #[must_use]
    pub fn adapter(&self) -> String {
        match (self.kind(), self.gpu_renderer()) {
            (CompositorKind::Gpu, Some(r)) => r.context().adapter_name(),
            _ => format!("cpu ({} threads)", rayon::current_num_threads()),
        }
    }

    /// A short description for panels and logs (`CPU compositor`, or the adapter's name).
    #[must_use]
    pub fn describe(&self) -> String {
        match self {
            Self::Cpu(_) => "CPU compositor".to_owned(),
            Self::Gpu(r) => format!("GPU compositor on {}", r.context().adapter_name()),
            Self::Fastest { gpu, .. } => {
                format!("CPU compositor or {} (the faster for each frame)", gpu.context().adapter_name())
            }
        }
    }
}

impl fmt::Debug for Compositor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.describe())
    }
}

#[cfg(test)]
mod tests {
    use glam::{Mat3, Vec3};
    use kasumi_core::scene::Projection;
    use kasumi_core::splat::{CellBasis, Splat};
    use kasumi_core::{Camera, View};

    use super::{CompositorKind, faster_for};

    fn view() -> View {
        let camera = Camera {
            position: Vec3::new(0.0, 0.0, 5.0),
            target: Vec3::ZERO,
            up: Vec3::Y,
            projection: Projection::Orthographic { height: 4.0 },
        };
        camera.view(640, 480)
    }

    /// `count` splats of cells `cell` world units wide at the film's centre.
    fn stream(count: usize, cell: f32) -> kasumi_core::SplatStream {
        let splat = Splat { centre: [0.0; 3], basis: 0, sigma: 1.0, colour: [1.0; 3], slope: 0 };
        kasumi_core::SplatStream {
            bases: vec![CellBasis::from_cell_axes(Mat3::from_diagonal(Vec3::splat(cell)))],
            splats: vec![splat; count],
        }
    }

    #[test]
    fn small_splats_go_to_the_cpu_and_large_ones_to_the_software_rasteriser() {
        // A pixel is 4/480 world units: cells of one pixel bound a few pixels, cells of 0.5
        // units (60 pixels) about 120² pixels, far past the crossover of ~170.
        let view = view();
        assert_eq!(faster_for(&view, &stream(100_000, 4.0 / 480.0)), CompositorKind::Cpu);
        assert_eq!(faster_for(&view, &stream(10_000, 0.5)), CompositorKind::Gpu);
        // Few splats never pay lavapipe's fixed cost per frame.
        assert_eq!(faster_for(&view, &stream(3, 0.5)), CompositorKind::Cpu);
    }
}

//! The one choice of compositor every caller makes: the CPU compositor of kasumi-core or the
//! headless wgpu renderer, behind one type, so `kasumi render`, `table`, `bench`, `study` and
//! the viewer pick, name and call it the same way.

use std::fmt;

use kasumi_core::compositor::CpuCompositor;
use kasumi_core::scene::View;
use kasumi_core::splat::{Compositing, SplatStream};
use kasumi_core::{Image, NoProgress, Progress};

use crate::{AdapterRequest, GpuContext, GpuError, HeadlessRenderer};

/// Where a splat stream is blended into an image.
pub enum Compositor {
    /// kasumi-core's multithreaded CPU compositor.
    Cpu(CpuCompositor),
    /// kasumi-gpu's headless renderer on its own device, read back into an [`Image`].
    Gpu(Box<HeadlessRenderer>),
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

    /// The GPU compositor when an adapter exists, else the CPU one and the reason (for the
    /// caller to print: the image is the same either way).
    #[must_use]
    pub fn auto() -> (Self, Option<GpuError>) {
        match Self::gpu() {
            Ok(c) => (c, None),
            Err(e) => (Self::cpu(), Some(e)),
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
        match self {
            Self::Cpu(c) => {
                let mut image = Image::new(view.width, view.height);
                c.composite_reporting(view, stream, compositing, &mut image, progress);
                Ok(image)
            }
            // The renderer makes its own image: a second one would double a large film's memory.
            Self::Gpu(r) => r.render(view, stream, compositing),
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
        }
        Ok(())
    }

    /// Which kind this is.
    #[must_use]
    pub fn kind(&self) -> CompositorKind {
        match self {
            Self::Cpu(_) => CompositorKind::Cpu,
            Self::Gpu(_) => CompositorKind::Gpu,
        }
    }

    /// The adapter's name, or `cpu (N threads)`.
    #[must_use]
    pub fn adapter(&self) -> String {
        match self {
            Self::Cpu(_) => format!("cpu ({} threads)", rayon::current_num_threads()),
            Self::Gpu(r) => r.context().adapter_name(),
        }
    }

    /// A short description for panels and logs (`CPU compositor`, or the adapter's name).
    #[must_use]
    pub fn describe(&self) -> String {
        match self {
            Self::Cpu(_) => "CPU compositor".to_owned(),
            Self::Gpu(r) => format!("GPU compositor on {}", r.context().adapter_name()),
        }
    }
}

impl fmt::Debug for Compositor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.describe())
    }
}

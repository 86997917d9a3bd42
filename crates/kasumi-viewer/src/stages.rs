//! The splat pipeline as the viewer drives it: kasumi-core's incremental [`Stages`] (each
//! stage re-run only when its inputs changed; its module doc says what each stage reads) and a
//! [`Compositor`] for the frames that need an image on the CPU side.
//!
//! The window draws [`SplatStages::stream`] on egui's own device ([`crate::gpu_view`]), with
//! no image on the CPU side. [`SplatStages::composite`] blends it into an [`Image`] when one is
//! needed (the CPU fallback, the reference comparison, "save image") with the CPU compositor
//! or kasumi-gpu's headless renderer with a read-back, and keeps the image until the stream
//! changes.

use std::time::Instant;

use kasumi_core::pipeline::{SplatSettings, StageTimes};
use kasumi_core::scene::View;
use kasumi_core::splat::SplatStream;
use kasumi_core::stages::Stages;
pub use kasumi_core::stages::StagesRun;
use kasumi_core::{Image, ModelError, Scene};
pub use kasumi_gpu::Compositor;
use kasumi_gpu::{CompositorKind, GpuError};

/// Why a stage failed.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// The scene or settings are out of range.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The GPU compositor failed.
    #[error("GPU compositor: {0}")]
    Gpu(#[from] GpuError),
}

/// The core's stages, a compositor and the image it last made.
#[derive(Debug)]
pub struct SplatStages {
    stages: Stages,
    compositor: Compositor,
    image: Image,
    /// The image shows the current stream.
    image_fresh: bool,
}

impl SplatStages {
    /// Empty stages; [`Self::composite`] blends with `compositor`. The first [`Self::update`]
    /// runs everything.
    #[must_use]
    pub fn new(compositor: Compositor) -> Self {
        Self { stages: Stages::new(), compositor, image: Image::new(0, 0), image_fresh: false }
    }

    /// Forgets everything (after opening another scene: the volumes and grids changed).
    pub fn reset(&mut self) {
        self.stages.reset();
        self.image_fresh = false;
    }

    /// [`Stages::update`]: brings the stream up to date with `scene` seen at `size`.
    pub fn update(
        &mut self,
        scene: &Scene,
        size: [u32; 2],
        settings: &SplatSettings,
        hold_levels: bool,
    ) -> Result<StagesRun, StageError> {
        let ran = self.stages.update(scene, size, settings, hold_levels)?;
        if ran.view {
            self.image_fresh = false;
        }
        Ok(ran)
    }

    /// The latest splat stream (back to front) and the view it was made for; `None` before the
    /// first update.
    #[must_use]
    pub fn stream(&self) -> Option<(&View, &SplatStream)> {
        self.stages.stream()
    }

    /// True when the CPU compositor is expected to draw the latest stream faster than a
    /// software rasteriser on the same cores ([`kasumi_gpu::faster_for`]): where the window
    /// composites on the CPU although its device could draw the stream.
    #[must_use]
    pub fn cpu_is_faster(&self) -> bool {
        self.stream().is_some_and(|(view, stream)| kasumi_gpu::faster_for(view, stream) == CompositorKind::Cpu)
    }

    /// Blends the latest stream into the image with the [`Compositor`] unless the image already
    /// shows it; the image is premultiplied radiance without the background.
    pub fn composite(&mut self) -> Result<&Image, StageError> {
        let compositing = self.stages.compositing();
        let (Some((view, stream)), false) = (self.stages.stream(), self.image_fresh) else { return Ok(&self.image) };
        let t = Instant::now();
        self.compositor.render_into(view, stream, compositing, &mut self.image)?;
        self.stages.set_composite_time(t.elapsed().as_secs_f64());
        self.image_fresh = true;
        Ok(&self.image)
    }

    /// The image of the last [`Self::composite`] (possibly of an older stream).
    #[must_use]
    pub fn image(&self) -> &Image {
        &self.image
    }

    /// Seconds each stage took the last time it ran (`composite`: the last
    /// [`Self::composite`], or what the caller recorded with [`Self::set_composite_time`]).
    #[must_use]
    pub fn times(&self) -> StageTimes {
        self.stages.times()
    }

    /// Records the time of compositing done by the caller (the GPU view).
    pub fn set_composite_time(&mut self, seconds: f64) {
        self.stages.set_composite_time(seconds);
    }

    /// The compositor [`Self::composite`] uses.
    #[must_use]
    pub fn compositor(&self) -> &Compositor {
        &self.compositor
    }

    /// Switches the compositor; the next [`Self::composite`] re-composites.
    pub fn set_compositor(&mut self, compositor: Compositor) {
        self.compositor = compositor;
        self.image_fresh = false;
    }

    /// Number of splats in the latest view.
    #[must_use]
    pub fn splat_count(&self) -> usize {
        self.stages.splat_count()
    }

    /// Instances per level of detail in the latest view levels (empty without level of detail).
    #[must_use]
    pub fn instances_per_level(&self) -> &[usize] {
        self.stages.instances_per_level()
    }

    /// Instances per level of detail in the latest light levels (empty without level of detail).
    #[must_use]
    pub fn instances_per_light_level(&self) -> &[usize] {
        self.stages.instances_per_light_level()
    }
}

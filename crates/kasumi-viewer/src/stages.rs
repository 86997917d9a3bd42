//! The splat pipeline as the viewer drives it: each stage re-run only when its inputs changed.
//!
//! The core's stages are plain functions over plain data (`kasumi_core::pipeline`): the light
//! pass writes shadow transmittances `Ti` into a [`LitScene`], the view pass shades and sorts
//! the voxels for the camera into a [`SplatStream`], and the CPU compositor blends that stream
//! into an [`Image`]. [`SplatStages::update`] compares what each stage reads with what it read
//! last time:
//!
//! - the **light pass** reads the light positions/directions, the extinction and attenuation
//!   curve of every material and the light-pass settings. It does *not* read irradiance or
//!   intensity (the view pass multiplies `Li` in), nor the camera;
//! - the **view pass** and the **compositor** read everything else that is cheap to compare:
//!   camera, image size, lights, materials, ambient and the compositing mode.
//!
//! So dragging the camera never touches the light pass, and dragging a light re-runs the light
//! pass and then the view.
//!
//! The compositor is the CPU one, or — when a wgpu adapter with `FLOAT32_BLENDABLE` exists —
//! kasumi-gpu's headless renderer, which draws the same stream with the same kernel and reads
//! the image back ([`Compositor`]). On this project's 2-core machine the GPU one (lavapipe) is
//! what makes the default cloud interactive: the CPU compositor evaluates the exact kernel for
//! every covered pixel of every splat and takes seconds per 800×600 frame. All scene-sized buffers (the records, the splat stream, the
//! compositor's bins, the image) live here and keep their capacity from frame to frame; the
//! [`LitScene`] is rebuilt only when the number of lights changes.

use std::fmt;
use std::time::Instant;

use glam::Vec3;
use kasumi_core::compositor::CpuCompositor;
use kasumi_core::light_pass::{self, LightPassSettings};
use kasumi_core::lit::LitScene;
use kasumi_core::pipeline::{SplatSettings, StageTimes};
use kasumi_core::scene::{AttenuationCurve, Camera, Light, Material};
use kasumi_core::splat::{Compositing, SplatStream};
use kasumi_core::view_pass::ViewPass;
use kasumi_core::{Image, ModelError, Scene};
use kasumi_gpu::{AdapterRequest, GpuContext, GpuError, HeadlessRenderer};

/// What the light pass reads.
#[derive(Clone, Debug, PartialEq)]
struct LightInputs {
    /// Direction or position per light (their strengths are applied in the view pass).
    geometry: Vec<(bool, Vec3)>,
    /// `γ` and attenuation curve per material.
    extinction: Vec<(f32, Option<AttenuationCurve>)>,
    settings: LightPassSettings,
}

impl LightInputs {
    fn of(scene: &Scene, settings: &LightPassSettings) -> Self {
        let geometry = scene
            .lights
            .iter()
            .map(|l| match *l {
                Light::Directional { direction, .. } => (true, direction),
                Light::Point { position, .. } => (false, position),
            })
            .collect();
        let extinction = scene.materials.iter().map(|m| (m.gamma, m.attenuation.clone())).collect();
        Self { geometry, extinction, settings: *settings }
    }
}

/// What the view pass and compositor read (beyond the light pass's output).
#[derive(Clone, Debug, PartialEq)]
struct ViewInputs {
    camera: Camera,
    size: [u32; 2],
    lights: Vec<Light>,
    materials: Vec<Material>,
    ambient: Vec3,
    compositing: Compositing,
}

impl ViewInputs {
    fn of(scene: &Scene, size: [u32; 2], compositing: Compositing) -> Self {
        Self {
            camera: scene.camera,
            size,
            lights: scene.lights.clone(),
            materials: scene.materials.clone(),
            ambient: scene.ambient,
            compositing,
        }
    }
}

/// Which compositor blends the splat stream.
pub enum Compositor {
    /// The multithreaded CPU rasterizer of `kasumi_core::compositor`.
    Cpu(CpuCompositor),
    /// kasumi-gpu's renderer on its own device, read back into an [`Image`].
    Gpu(Box<HeadlessRenderer>),
}

impl Compositor {
    /// The GPU compositor on the adapter `KASUMI_ADAPTER` names (any with `FLOAT32_BLENDABLE`),
    /// or the CPU one with the reason there is none.
    #[must_use]
    pub fn best() -> (Self, Option<String>) {
        match GpuContext::new(&AdapterRequest::from_env()) {
            Ok(ctx) => (Self::Gpu(Box::new(HeadlessRenderer::new(ctx))), None),
            Err(e) => (Self::Cpu(CpuCompositor::default()), Some(e.to_string())),
        }
    }

    /// A short description for the panel and the bench (`CPU`, or the adapter's name).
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

/// Which stages one [`SplatStages::update`] ran.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StagesRun {
    /// The light pass ran.
    pub light_pass: bool,
    /// The view pass and the compositor ran (the image changed).
    pub view: bool,
}

/// The splat pipeline's buffers and the inputs they were computed from.
#[derive(Debug)]
pub struct SplatStages {
    lit: Option<LitScene>,
    view_pass: ViewPass,
    stream: SplatStream,
    compositor: Compositor,
    image: Image,
    light_inputs: Option<LightInputs>,
    view_inputs: Option<ViewInputs>,
    times: StageTimes,
}

impl SplatStages {
    /// Empty stages compositing with `compositor`; the first [`Self::update`] runs everything.
    #[must_use]
    pub fn new(compositor: Compositor) -> Self {
        Self {
            lit: None,
            view_pass: ViewPass::new(),
            stream: SplatStream::default(),
            compositor,
            image: Image::new(0, 0),
            light_inputs: None,
            view_inputs: None,
            times: StageTimes::default(),
        }
    }

    /// Forgets everything (after opening another scene: the volumes and grids changed).
    pub fn reset(&mut self) {
        self.lit = None;
        self.light_inputs = None;
        self.view_inputs = None;
    }

    /// Brings the image up to date with `scene` seen at `size`, running only the stages whose
    /// inputs changed. The scene must be valid (the caller validates edits).
    pub fn update(&mut self, scene: &Scene, size: [u32; 2], settings: &SplatSettings) -> Result<StagesRun, StageError> {
        let mut ran = StagesRun::default();
        let light = LightInputs::of(scene, &settings.light);
        let mut lit = match self.lit.take() {
            Some(lit) if lit.light_count() == scene.lights.len() => lit,
            _ => {
                self.light_inputs = None;
                LitScene::new(scene)
            }
        };
        if self.light_inputs.as_ref() != Some(&light) {
            let t = Instant::now();
            let result = light_pass::run(scene, &settings.light, &mut lit);
            self.times.light_pass = t.elapsed().as_secs_f64();
            // On failure `lit` is dropped, so the next update starts from fresh records.
            result?;
            self.light_inputs = Some(light);
            ran.light_pass = true;
        }
        let lit = self.lit.insert(lit);
        let view_inputs = ViewInputs::of(scene, size, settings.compositing);
        if ran.light_pass || self.view_inputs.as_ref() != Some(&view_inputs) {
            let view = scene.camera.view(size[0], size[1]);
            let t = Instant::now();
            self.view_pass.run(scene, lit, &view, &mut self.stream);
            self.times.view_pass = t.elapsed().as_secs_f64();
            let t = Instant::now();
            match &mut self.compositor {
                Compositor::Cpu(c) => c.composite(&view, &self.stream, settings.compositing, &mut self.image),
                Compositor::Gpu(r) => self.image = r.render(&view, &self.stream, settings.compositing)?,
            }
            self.times.composite = t.elapsed().as_secs_f64();
            self.view_inputs = Some(view_inputs);
            ran.view = true;
        }
        Ok(ran)
    }

    /// The latest image: premultiplied radiance without the background.
    #[must_use]
    pub fn image(&self) -> &Image {
        &self.image
    }

    /// Seconds each stage took the last time it ran.
    #[must_use]
    pub fn times(&self) -> StageTimes {
        self.times
    }

    /// The compositor in use.
    #[must_use]
    pub fn compositor(&self) -> &Compositor {
        &self.compositor
    }

    /// Switches the compositor; the next update re-composites.
    pub fn set_compositor(&mut self, compositor: Compositor) {
        self.compositor = compositor;
        self.view_inputs = None;
    }

    /// Number of splats in the latest view.
    #[must_use]
    pub fn splat_count(&self) -> usize {
        self.stream.splats.len()
    }
}

//! The splat method end to end on the CPU: light pass → lit volumes → view pass → compositor,
//! with the seconds spent in each stage. The CLI's `--method splat --backend cpu` calls
//! [`render_splat`]; a viewer or engine calls the stages itself to skip the light pass when
//! only the camera moves.

use std::time::Instant;

use crate::compositor::{CpuCompositor, DEFAULT_TILE};
use crate::error::ModelError;
use crate::image::Image;
use crate::light_pass::{self, LightPassSettings};
use crate::lit::LitScene;
use crate::lod::{Lod, LodSettings};
use crate::scene::{Scene, View};
use crate::splat::{Compositing, SplatStream};
use crate::view_pass::ViewPass;

/// Settings of the splat method.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SplatSettings {
    /// Light pass ordering and buffer resolution.
    pub light: LightPassSettings,
    /// Physical or paper-look blending.
    pub compositing: Compositing,
    /// CPU compositor tile edge in pixels.
    pub tile: u32,
    /// Level of detail ([`crate::lod`]): every instance drawn, in both passes, at the level its
    /// screen footprint and optical depth per cell allow; `None` draws level 0.
    #[serde(default)]
    pub lod: Option<LodSettings>,
}

impl Default for SplatSettings {
    fn default() -> Self {
        Self {
            light: LightPassSettings::default(),
            compositing: Compositing::Physical,
            tile: DEFAULT_TILE,
            lod: Some(LodSettings::default()),
        }
    }
}

impl SplatSettings {
    /// The paper's look and light pass: per-box buffers and clamped straight-alpha blending.
    #[must_use]
    pub fn paper() -> Self {
        Self {
            light: LightPassSettings { mode: light_pass::LightPassMode::PaperBoxes, ..LightPassSettings::default() },
            compositing: Compositing::Paper,
            ..Self::default()
        }
    }
}

/// Wall-clock seconds per stage.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StageTimes {
    /// Occupancies and shadow transmittances for every light.
    pub light_pass: f64,
    /// Shading for the view and the back-to-front sort.
    pub view_pass: f64,
    /// CPU compositing.
    pub composite: f64,
}

impl StageTimes {
    /// Sum of the stages.
    #[must_use]
    pub fn total(&self) -> f64 {
        self.light_pass + self.view_pass + self.composite
    }
}

/// Renders `scene` with the splat method on the CPU. The scene is validated first; errors name
/// the offending scene or settings field.
pub fn render_splat(scene: &Scene, settings: &SplatSettings) -> Result<(Image, StageTimes), ModelError> {
    let (view, stream, mut times) = splat_stream(scene, settings)?;
    let t = Instant::now();
    let mut image = Image::new(view.width, view.height);
    CpuCompositor::new(settings.tile).composite(&view, &stream, settings.compositing, &mut image);
    times.composite = t.elapsed().as_secs_f64();
    Ok((image, times))
}

/// Every stage before compositing (validation, level of detail, light pass, view pass): the
/// view and the sorted, shaded stream that a compositor — this crate's or kasumi-gpu's —
/// draws. `composite` is left at zero in the returned times.
pub fn splat_stream(scene: &Scene, settings: &SplatSettings) -> Result<(View, SplatStream, StageTimes), ModelError> {
    scene.validate()?;
    let mut times = StageTimes::default();
    let t = Instant::now();
    let view = scene.view();
    // The mip chains and the level choice count as light pass time.
    let coarse;
    let scene = match &settings.lod {
        Some(lod) => {
            coarse = Lod::new(scene, lod)?.apply(scene, &view, lod).0;
            &coarse
        }
        None => scene,
    };
    let mut lit = LitScene::new(scene);
    light_pass::run(scene, &settings.light, &mut lit)?;
    times.light_pass = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let mut stream = SplatStream::default();
    ViewPass::new().run(scene, &lit, &view, &mut stream);
    times.view_pass = t.elapsed().as_secs_f64();
    Ok((view, stream, times))
}

//! The splat method end to end on the CPU: light pass → lit volumes → view pass → compositor,
//! with the seconds spent in each stage. The CLI's `--method splat --backend cpu` calls
//! [`render_splat`]; a viewer or engine calls the stages itself to skip the light pass when
//! only the camera moves: [`light_stage`] (the light pass at the instances' light levels,
//! which with [`LightLevels::Separate`] do not depend on the camera) and [`view_stage`] (the
//! view pass at their view levels, reading `Ti` across levels).

use std::borrow::Cow;
use std::time::Instant;

use crate::compositor::{CpuCompositor, DEFAULT_TILE};
use crate::error::ModelError;
use crate::image::Image;
use crate::light_pass::{self, LightPassSettings};
use crate::lit::LitScene;
use crate::lod::{LightLevels, Lod, LodSettings};
use crate::merge::{MergeSettings, MergeStats, merge_instances};
use crate::occlusion::OcclusionSettings;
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
    /// Level of detail ([`crate::lod`]): every instance drawn at the level its screen
    /// footprint and optical depth per cell allow, and lit at the level its light-space
    /// footprint allows ([`LodSettings::light_levels`]); `None` draws level 0.
    #[serde(default)]
    pub lod: Option<LodSettings>,
    /// Occlusion culling ([`crate::occlusion`]): voxels behind layers already opaque from the
    /// eye are left out (on by default: it changes no pixel by more than `ε` times the
    /// brightest source hidden, and pays for itself on large scenes, docs/lod.md §2); `None`
    /// draws them all.
    #[serde(default)]
    pub occlusion: Option<OcclusionSettings>,
    /// Instance merging ([`crate::merge`]): groups of many instances of one material drawn as
    /// one coarse grid each; `None` (the default) draws every instance.
    #[serde(default)]
    pub merge: Option<MergeSettings>,
}

impl Default for SplatSettings {
    fn default() -> Self {
        Self {
            light: LightPassSettings::default(),
            compositing: Compositing::Physical,
            tile: DEFAULT_TILE,
            lod: Some(LodSettings::default()),
            occlusion: Some(OcclusionSettings::default()),
            merge: None,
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

/// One point of the quality sweep (docs/lod.md §3): the three knobs that trade error for time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweepPoint {
    /// [`LodSettings::bias`]: largest drawn cell edge in pixels.
    pub bias: f32,
    /// Shadow-buffer texels per cell edge ([`light_pass::BufferResolution::Auto`]); below 1 the
    /// light pass also draws coarser levels (cells of at most one texel).
    pub texels_per_cell: f32,
    /// Occlusion culling's `ε` ([`OcclusionSettings::epsilon`], one-pixel texels), or off.
    pub occlusion: Option<f32>,
}

impl SweepPoint {
    /// Every combination the sweep measures: bias × texels per cell × culling.
    #[must_use]
    pub fn all() -> Vec<Self> {
        let mut out = Vec::new();
        for bias in [0.5, 1.0, 2.0] {
            for texels_per_cell in [1.0, 0.5, 0.25] {
                for occlusion in [None, Some(1e-3)] {
                    out.push(Self { bias, texels_per_cell, occlusion });
                }
            }
        }
        out
    }

    /// The splat settings of this point (everything else at its default).
    #[must_use]
    pub fn settings(&self) -> SplatSettings {
        let d = SplatSettings::default();
        SplatSettings {
            light: LightPassSettings {
                resolution: light_pass::BufferResolution::Auto { texels_per_cell: self.texels_per_cell },
                ..d.light
            },
            lod: Some(LodSettings { bias: self.bias, ..LodSettings::default() }),
            occlusion: self.occlusion.map(|epsilon| OcclusionSettings { epsilon, texel_px: 1 }),
            ..d
        }
    }
}

/// A quality level: the cheapest point of the measured sweep (docs/lod.md §3,
/// `tests/lod.rs::quality_sweep`) whose error budget it meets on the core test scenes, the
/// sub-pixel spheres and a small cloud. The budget is the largest increase of relL2 against
/// the reference, over those scenes, compared with the finest point.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Quality {
    /// Budget 5% relL2 added.
    Low,
    /// Budget 3% relL2 added.
    Medium,
    /// Budget 0.2% relL2 added: the defaults.
    High,
}

impl Quality {
    /// Every level, cheapest first.
    pub const ALL: [Self; 3] = [Self::Low, Self::Medium, Self::High];

    /// The error budget: the largest relL2 against the reference this level may add over the
    /// finest settings.
    #[must_use]
    pub fn budget(self) -> f64 {
        match self {
            Self::Low => 0.05,
            Self::Medium => 0.03,
            Self::High => 0.002,
        }
    }

    /// The cheapest level whose budget is within `target_rel_l2`, `None` when even `High`'s is
    /// above it.
    #[must_use]
    pub fn for_target(target_rel_l2: f64) -> Option<Self> {
        Self::ALL.into_iter().find(|q| q.budget() <= target_rel_l2)
    }

    /// The sweep point this level chose (docs/lod.md §3).
    #[must_use]
    pub fn point(self) -> SweepPoint {
        match self {
            Self::Low => SweepPoint { bias: 1.0, texels_per_cell: 0.5, occlusion: Some(1e-3) },
            Self::Medium => SweepPoint { bias: 1.0, texels_per_cell: 1.0, occlusion: Some(1e-3) },
            Self::High => SweepPoint { bias: 0.5, texels_per_cell: 1.0, occlusion: Some(1e-3) },
        }
    }

    /// The splat settings of this level.
    #[must_use]
    pub fn settings(self) -> SplatSettings {
        self.point().settings()
    }

    /// Lower-case name (`low`, `medium`, `high`).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Low => "low",
            Self::Medium => "medium",
            Self::High => "high",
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

/// The light pass's output and the scene it ran on (every instance at its light level).
#[derive(Clone, Debug)]
pub struct LightStage {
    /// The scene at the light levels (the same volumes, in the same order).
    pub scene: Scene,
    /// Shadow transmittances of `scene`'s voxels.
    pub lit: LitScene,
}

/// The light pass for `scene` at the levels `lod` chooses (level 0 without `lod`). With
/// [`LightLevels::Separate`] (the default) the levels come from the light-space footprint and
/// `view` is not read, so the result serves every camera; with [`LightLevels::SameAsView`]
/// they are `view`'s. `lod` must be built from `scene` with `settings.lod`.
pub fn light_stage(
    scene: &Scene,
    lod: Option<&Lod>,
    settings: &SplatSettings,
    view: &View,
) -> Result<LightStage, ModelError> {
    let (light_scene, light) = match (lod, &settings.lod) {
        (Some(lod), Some(ls)) => match ls.light_levels {
            LightLevels::Separate => {
                let texels = light_pass::texels_at_volumes(scene, &settings.light)?;
                let coarse = lod.apply_light(scene, ls, &texels).0;
                let light = settings.light.for_coarser(scene, &coarse);
                (coarse, light)
            }
            LightLevels::SameAsView => (lod.apply(scene, view, ls).0, settings.light),
        },
        _ => (scene.clone(), settings.light),
    };
    let mut lit = LitScene::new(&light_scene);
    light_pass::run(&light_scene, &light, &mut lit)?;
    Ok(LightStage { scene: light_scene, lit })
}

/// The view pass for `view` at the levels `lod` chooses, with the `Ti` of `light` (made by
/// [`light_stage`] for the same scene and settings) into `out`, reusing `pass`'s buffers, with
/// `settings.occlusion`.
pub fn view_stage(
    scene: &Scene,
    lod: Option<&Lod>,
    settings: &SplatSettings,
    light: &LightStage,
    view: &View,
    pass: &mut ViewPass,
    out: &mut SplatStream,
) {
    pass.set_occlusion(settings.occlusion);
    match (lod, &settings.lod) {
        (Some(lod), Some(ls)) => {
            let coarse = lod.apply(scene, view, ls).0;
            pass.run_with_light(&coarse, &light.scene, &light.lit, view, out);
        }
        _ => pass.run_with_light(scene, &light.scene, &light.lit, view, out),
    }
}

/// The scene the splat stages draw: `scene` itself, or merged by `settings.merge`
/// ([`crate::merge`]), with what merging did.
pub fn merged_scene<'a>(
    scene: &'a Scene,
    settings: &SplatSettings,
) -> Result<(Cow<'a, Scene>, MergeStats), ModelError> {
    match &settings.merge {
        Some(m) => merge_instances(scene, m).map(|(s, stats)| (Cow::Owned(s), stats)),
        None => Ok((Cow::Borrowed(scene), MergeStats::default())),
    }
}

/// Every stage before compositing (validation, instance merging, level of detail, light pass, view pass): the
/// view and the sorted, shaded stream that a compositor — this crate's or kasumi-gpu's —
/// draws. `composite` is left at zero in the returned times.
pub fn splat_stream(scene: &Scene, settings: &SplatSettings) -> Result<(View, SplatStream, StageTimes), ModelError> {
    scene.validate()?;
    let mut times = StageTimes::default();
    let t = Instant::now();
    // Merging, like the mip chains, counts as light pass time.
    let (scene, _) = merged_scene(scene, settings)?;
    let scene = &*scene;
    let view = scene.view();
    // The mip chains and the level choice count as light pass time.
    let lod = settings.lod.as_ref().map(|ls| Lod::new(scene, ls)).transpose()?;
    let light = light_stage(scene, lod.as_ref(), settings, &view)?;
    times.light_pass = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let mut stream = SplatStream::default();
    view_stage(scene, lod.as_ref(), settings, &light, &view, &mut ViewPass::new(), &mut stream);
    times.view_pass = t.elapsed().as_secs_f64();
    Ok((view, stream, times))
}

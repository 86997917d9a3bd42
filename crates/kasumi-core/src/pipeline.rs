//! The splat method end to end: light pass → lit volumes → view pass → compositor, with the
//! seconds spent in each stage. Everything before compositing runs through
//! [`crate::stages::Stages`], the one implementation of the stage sequence: one-shot callers
//! (`kasumi render`, `table`, `bench`, `study`) through [`splat_stream`] and [`render_splat`]
//! (which adds the CPU compositor); the viewer and engines keep a `Stages` so that a camera
//! move re-runs only the view pass. [`light_stage`] and [`view_stage`] are the two passes as
//! plain functions over caller-held buffers (the light pass at the instances' light levels,
//! which with [`LightLevels::Separate`] (the default) do not depend on the camera; the view
//! pass at their
//! view levels, reading `Ti` across levels), for measuring one pass alone.

use std::time::Instant;

use crate::compositor::{CpuCompositor, DEFAULT_TILE};
use crate::error::ModelError;
use crate::image::Image;
use crate::light_pass::{self, LightPassSettings};
use crate::lit::LitScene;
use crate::lod::{LightLevels, Lod, LodSettings};
use crate::merge::{self, MergeSettings, MergeStats};
use crate::occlusion::OcclusionSettings;
use crate::progress::{NoProgress, Progress};
use crate::refine::{RefineSettings, RefineStats};
use crate::scene::{Scene, View};
use crate::splat::{Compositing, SplatStream};
use crate::stages::Stages;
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
    /// Refinement below level 0 ([`crate::refine`]): instances with hard edges or thick cells
    /// drawn and lit on half cells, exactly resampled, while their cells stay wider than a
    /// pixel (on by default); `None` draws every instance at its own cells or coarser.
    #[serde(default)]
    pub refine: Option<RefineSettings>,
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
            refine: Some(RefineSettings::default()),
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
            refine: None,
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
/// `quality_sweep` in kasumi-scenes' `tests/lod_cloud.rs`) whose error budget it meets on the core test scenes, the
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

    /// The cheapest level whose budget, added to `predicted_rel_l2` (the scene's error at the
    /// finest level, [`crate::predict::predict`], or 0 to compare budgets alone), is within
    /// `target_rel_l2`; `None` when even `High` is predicted above it.
    #[must_use]
    pub fn for_target(target_rel_l2: f64, predicted_rel_l2: f64) -> Option<Self> {
        Self::ALL.into_iter().find(|q| predicted_rel_l2 + q.budget() <= target_rel_l2)
    }

    /// The sweep point this level chose (docs/lod.md §3).
    #[must_use]
    pub fn point(self) -> SweepPoint {
        match self {
            Self::Low => SweepPoint { bias: 0.5, texels_per_cell: 0.5, occlusion: Some(1e-3) },
            // No cheaper point of the sweep adds under 3%: a coarser view level costs the
            // sub-pixel spheres what their box-filtered level 0 resolves.
            Self::Medium => SweepPoint { bias: 0.5, texels_per_cell: 1.0, occlusion: Some(1e-3) },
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
    let StreamReport { view, stream, mut times, .. } = splat_stream(scene, settings)?;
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
/// [`LightLevels::Separate`] (the default) the levels come from the light-space footprint at
/// the finest cell and `view` is not read, so the result serves every camera; with
/// [`LightLevels::FollowView`] the shadow texel is no finer than the finest cell `view` draws
/// ([`Lod::light_octaves`]) and no instance is lit finer than `view` draws it; with
/// [`LightLevels::SameAsView`] they are `view`'s. `lod` must be built from `scene` with `settings.lod`.
pub fn light_stage(
    scene: &Scene,
    lod: Option<&Lod>,
    settings: &SplatSettings,
    view: &View,
) -> Result<LightStage, ModelError> {
    let (light_scene, light) = match (lod, &settings.lod) {
        (Some(lod), Some(ls)) => match ls.light_levels {
            LightLevels::FollowView => {
                let view_levels: Vec<u32> = (0..scene.volumes.len()).map(|i| lod.level(scene, view, ls, i)).collect();
                let light = settings.light.coarsened(lod.light_octaves(scene, &view_levels, ls.max_level));
                let texels = light_pass::texels_at_volumes(scene, &light)?;
                let coarse = lod.apply_light(scene, ls, &texels, Some(&view_levels)).0;
                let light = light.for_coarser(scene, &coarse);
                (coarse, light)
            }
            LightLevels::Separate => {
                let texels = light_pass::texels_at_volumes(scene, &settings.light)?;
                let coarse = lod.apply_light(scene, ls, &texels, None).0;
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

/// What the stages before compositing made and did ([`splat_stream`]).
#[derive(Clone, Debug)]
pub struct StreamReport {
    /// The camera resolved for the film.
    pub view: View,
    /// The shaded splats, back to front.
    pub stream: SplatStream,
    /// Seconds per stage (`composite` zero: the caller composites).
    pub times: StageTimes,
    /// What the passes drew.
    pub stats: StreamStats,
}

/// Counts of what the stages drew, for reports (`kasumi table`, `bench`, `--stats`).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct StreamStats {
    /// Instances per view level (empty without level of detail).
    pub instances_per_level: Vec<usize>,
    /// Instances per light level (empty without level of detail).
    pub instances_per_light_level: Vec<usize>,
    /// Octaves the automatic shadow texel is coarser than the finest stored cell, following
    /// the finest cell the view draws ([`Lod::light_octaves`]).
    pub light_octaves: u32,
    /// Voxels of the scene at the view levels (the merged scene's, with merging).
    pub drawn_voxels: usize,
    /// What instance merging did.
    pub merge: MergeStats,
    /// What refinement below level 0 did.
    pub refine: RefineStats,
    /// Voxels occlusion culling left out.
    pub occluded: usize,
    /// Of `occluded`, the voxels left out a brick at a time before they were shaded.
    pub occluded_unshaded: usize,
    /// Volumes occlusion culling left out whole, before shading their voxels.
    pub occluded_volumes: usize,
    /// Splats in the stream.
    pub splats: usize,
}

/// Every stage before compositing (validation, instance merging, level of detail, light pass,
/// view pass), run once through [`Stages`]: the view and the sorted, shaded stream that a
/// compositor — this crate's or kasumi-gpu's — draws, and what was drawn. Merging, the mip
/// chains and the choice of levels count as light-pass time.
pub fn splat_stream(scene: &Scene, settings: &SplatSettings) -> Result<StreamReport, ModelError> {
    splat_stream_reporting(scene, settings, &NoProgress)
}

/// [`splat_stream`], naming each stage to `progress` as it starts ([`Stages::update_reporting`]).
pub fn splat_stream_reporting(
    scene: &Scene,
    settings: &SplatSettings,
    progress: &dyn Progress,
) -> Result<StreamReport, ModelError> {
    scene.validate()?;
    let t = Instant::now();
    let mut stages = Stages::new();
    stages.update_reporting(scene, [scene.film.width, scene.film.height], settings, false, progress)?;
    report_of(stages, t.elapsed().as_secs_f64())
}

/// [`splat_stream_reporting`] and, for each of `parts` in turn, the stream with only that
/// part of the source shaded ([`Stages::part_stream`]), handed to `each` with its index: the
/// same splats, order and opacities, so that composited with the same compositor the parts'
/// images add up to the image. Each part costs one more view pass; one part's stream is in
/// memory at a time besides the image's.
pub fn splat_stream_parts<E: From<ModelError>>(
    scene: &Scene,
    settings: &SplatSettings,
    parts: &[crate::view_pass::SourcePart],
    progress: &dyn Progress,
    mut each: impl FnMut(usize, &View, &SplatStream) -> Result<(), E>,
) -> Result<StreamReport, E> {
    scene.validate()?;
    let t = Instant::now();
    let mut stages = Stages::new();
    stages.update_reporting(scene, [scene.film.width, scene.film.height], settings, false, progress)?;
    let total = t.elapsed().as_secs_f64();
    let mut part_seconds = 0.0;
    let mut stream = SplatStream::default();
    for (i, &part) in parts.iter().enumerate() {
        progress.stage("view pass");
        let t = Instant::now();
        stages.part_stream(scene, part, &mut stream);
        part_seconds += t.elapsed().as_secs_f64();
        let view =
            stages.stream().map(|(v, _)| *v).ok_or_else(|| ModelError::new("scene", "the stages drew no view"))?;
        each(i, &view, &stream)?;
    }
    let mut report = report_of(stages, total)?;
    report.times.view_pass += part_seconds;
    Ok(report)
}

/// What [`Stages`] drew and how long it took, `total` seconds in all; the stream is moved out.
fn report_of(stages: Stages, total: f64) -> Result<StreamReport, ModelError> {
    let mut times = stages.times();
    times.light_pass = (total - times.view_pass).max(0.0);
    let stats = StreamStats {
        instances_per_level: stages.instances_per_level().to_vec(),
        instances_per_light_level: stages.instances_per_light_level().to_vec(),
        light_octaves: stages.light_octaves(),
        drawn_voxels: stages.drawn_voxels(),
        merge: stages.merge_stats(),
        refine: stages.refine_stats().clone(),
        occluded: stages.occluded(),
        occluded_unshaded: stages.occluded_unshaded(),
        occluded_volumes: stages.occluded_volumes(),
        splats: stages.splat_count(),
    };
    let (view, stream) = stages.into_stream().ok_or_else(|| ModelError::new("scene", "the stages drew no view"))?;
    Ok(StreamReport { view, stream, times, stats })
}

/// Bytes per drawn voxel at the peak of a one-shot render, besides its `Ti` records: the 36 B
/// splat, 16 B of sort keys and order, and the light pass's sort buffers (docs/lod.md §4
/// measures 55.9 B per drawn splat of 32 B; the splat's source slope adds 4).
const BYTES_PER_DRAWN_VOXEL: u64 = 60;

/// Bytes of one `Ti` record (unorm16) per voxel and light.
const BYTES_PER_TI: u64 = 2;

/// Estimated peak bytes of a splat render of `scene` with `settings` on the CPU, computed from
/// the scene's sizes alone (cheap: nothing is allocated, the grids' largest densities are read
/// once), so that a caller can refuse a render that cannot fit before it starts. It adds:
///
/// - the grids (density and their channels, 4 B a value) and, with level of detail, their mip
///   chains (1/7 more) and occupancies (4 B a cell);
/// - per instance, its voxels at the level that [`crate::lod`] would draw it (the screen
///   footprint and the optical depth per cell, estimated from the grid's largest density;
///   [`drawn_voxel_estimate`]) times `BYTES_PER_DRAWN_VOXEL` plus 2 B of `Ti` per light;
/// - one shadow buffer per light (six faces for a point light) and its copy, 4 B a texel;
/// - the film (16 B a pixel).
///
/// With `settings.merge`, each group that instance merging would merge counts as its merged
/// grid ([`merge::planned`]): 8 B a cell of density and occupancy and 8 B a cell per thread
/// while it is built (20 B and 20 B with an emission channel), every cell drawn at level 0, in place of the group's instances (a group that the
/// merge then refuses for its clumping is drawn as instances, which this does not count).
/// Frustum and occlusion culling only lower the peak, and are not counted; refinement below
/// level 0 ([`crate::refine`]) is.
#[must_use]
pub fn memory_estimate(scene: &Scene, settings: &SplatSettings) -> u64 {
    let lights = scene.lights.len() as u64;
    let mip = |bytes: u64| if settings.lod.is_some() { bytes + bytes / 7 } else { bytes };
    let threads = rayon::current_num_threads().max(1) as u64;
    // Merged cells, weighted by their bytes over 8 (density and occupancy; an emission channel).
    let merged: u64 = settings.merge.map_or(0, |m| {
        merge::planned(scene, &m)
            .iter()
            .map(|p| p.dims.as_u64vec3().element_product() * if p.emits { 20 } else { 8 } / 8)
            .sum()
    });
    let grids: u64 = scene
        .grids
        .iter()
        // The channels and a 4-byte occupancy per cell.
        .map(|g| mip(g.channel_bytes() + 4 * g.len() as u64))
        .sum::<u64>()
        + mip(8 * merged)
        + 8 * threads * merged;
    let voxels = drawn_voxel_estimate(scene, settings);
    let extent = {
        let b = scene.bounds();
        (b.max - b.min).max_element()
    };
    let finest = scene
        .volumes
        .iter()
        .map(|v| v.transform.cell_size(scene.grid_of(v).dims()).min_element())
        .fold(f32::INFINITY, f32::min);
    let side = match settings.light.resolution {
        light_pass::BufferResolution::Auto { texels_per_cell } => (extent / finest * texels_per_cell).ceil(),
        light_pass::BufferResolution::Texels(n) => n as f32,
    };
    let side = if side.is_finite() { (side as u64).clamp(1, u64::from(settings.light.max_side)) } else { 1 };
    let buffers: u64 = scene
        .lights
        .iter()
        .map(|l| if matches!(l, crate::scene::Light::Point { .. }) { 6 } else { 1 } * side * side * 4 * 2)
        .sum();
    let film = u64::from(scene.film.width) * u64::from(scene.film.height) * 16;
    grids + voxels * (BYTES_PER_DRAWN_VOXEL + BYTES_PER_TI * lights) + buffers + film
}

/// The voxels a splat render of `scene` draws, estimated as [`memory_estimate`] does: every
/// instance at the level of detail its screen footprint and optical depth per cell allow
/// (level 0 without level of detail), its non-empty cells at level 0 and every cell at coarser
/// levels, or every cell of its refined grid where it is refined ([`crate::refine`]), before
/// culling; with `settings.merge`, every cell of each merged grid in place of its group.
#[must_use]
pub fn drawn_voxel_estimate(scene: &Scene, settings: &SplatSettings) -> u64 {
    let view = scene.view();
    let lod = settings.lod;
    let mut in_group = vec![false; scene.volumes.len()];
    let mut merged = 0;
    for plan in settings.merge.map(|m| merge::planned(scene, &m)).unwrap_or_default() {
        merged += plan.dims.as_u64vec3().element_product();
        for i in plan.instances {
            in_group[i] = true;
        }
    }
    // Per grid, in one pass: the largest density (for the optical depth) and the share of
    // non-empty cells (empty ones are never drawn).
    let (max_density, filled): (Vec<f32>, Vec<f64>) = scene
        .grids
        .iter()
        .map(|g| {
            let (max, count) = g.density().iter().fold((0.0f32, 0u64), |(m, n), &d| (m.max(d), n + u64::from(d > 0.0)));
            (max, count as f64 / g.len().max(1) as f64)
        })
        .unzip();
    // Refinement below level 0 is chosen as the stages will (cheap: a loop over the instances
    // and one over each candidate grid's faces).
    let refined = settings
        .refine
        .map(|rs| crate::refine::choose(scene, &view, &rs, &mut crate::refine::RefineCache::default(), |_| true).0);
    merged
        + (0..scene.volumes.len())
            .filter(|&i| !in_group[i])
            .map(|i| {
                let v = &scene.volumes[i];
                let dims = scene.grid_of(v).dims();
                if let Some(l) = refined.as_ref().map(|r| r[i]).filter(|&l| l > 0) {
                    // A refined instance is drawn at every one of its refined cells.
                    return ((dims.as_u64vec3() + 1) * (1 << l) - 1).element_product();
                }
                let level = lod.map_or(0, |ls| {
                    // What `Lod::level` decides, without building the mip chains: the footprint at
                    // the nearest depth, and the optical depth of a cell at the grid's peak density
                    // (a coarser cell of the chain is at most as dense, twice as long).
                    let bounds = scene.volume_bounds(i);
                    let radius = 0.5 * (bounds.max - bounds.min).length();
                    let nearest = (bounds.centre() - view.position).dot(view.forward) - radius;
                    let pixel = if view.orthographic || nearest > 0.0 { view.pixel_world_size(nearest) } else { 0.0 };
                    let cell = v.transform.cell_size(dims).max_element();
                    let tau0 = scene.material_of(v).gamma * v.density_scale * max_density[v.grid] * cell;
                    let by_tau = (0..ls.max_level).take_while(|&l| tau0 * (2u32 << l) as f32 <= ls.max_tau).count();
                    crate::lod::view_level(pixel, cell, ls.bias, ls.max_level).min(by_tau as u32)
                });
                let cells = (dims.as_u64vec3() >> u64::from(level)).max(glam::U64Vec3::ONE).element_product();
                // Coarser levels fill in (a coarse cell is non-empty when any of its fine ones is):
                // only level 0 is known to keep the grid's share of empty cells.
                if level == 0 { (cells as f64 * filled[v.grid]).ceil() as u64 } else { cells }
            })
            .sum::<u64>()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// With merging, a group counts as its merged grid: every cell of it, in place of the
    /// instances, and the estimate falls where the merged grid is smaller than the instances.
    #[test]
    fn estimates_count_a_merged_group_as_its_grid() {
        let scene = crate::test_scenes::many_boxes(3000, 96, 72);
        let unmerged = SplatSettings { merge: None, ..SplatSettings::default() };
        let merged = SplatSettings { merge: Some(MergeSettings::with_cells(64)), ..unmerged };
        let plan = merge::planned(&scene, &merged.merge.unwrap());
        assert_eq!(plan.len(), 1, "one material, one group");
        assert_eq!(plan[0].instances.len(), 3000);
        let cells = plan[0].dims.as_u64vec3().element_product();
        let (built, _) = merge::merge_instances(&scene, &merged.merge.unwrap()).unwrap();
        assert_eq!(built.grids.last().unwrap().dims(), plan[0].dims, "the plan is the merge's grid");
        assert_eq!(drawn_voxel_estimate(&scene, &merged), cells);
        assert!(drawn_voxel_estimate(&scene, &unmerged) > cells);
        assert!(memory_estimate(&scene, &merged) < memory_estimate(&scene, &unmerged));
    }

    /// Linux `/proc/self/status` field `key` (`VmHWM:`, `VmRSS:`) in bytes.
    fn status(key: &str) -> u64 {
        let s = std::fs::read_to_string("/proc/self/status").expect("Linux /proc/self/status");
        let line = s.lines().find(|l| l.starts_with(key)).expect("a VmHWM/VmRSS line");
        line.split_whitespace().nth(1).and_then(|v| v.parse::<u64>().ok()).expect("kB") * 1024
    }

    /// Set in the test binary this test runs again, alone, to measure.
    const CHILD: &str = "KASUMI_MEMORY_ESTIMATE_CHILD";

    /// The estimate against the measured peak (`VmHWM` reset through `/proc/self/clear_refs`)
    /// of a render of 64 overlapping 32³ boxes, 2.1 M voxels drawn at level 0. The peak is the
    /// whole process's, so the test runs itself again in a process of its own, where no other
    /// test allocates.
    #[test]
    fn memory_estimate_is_within_a_factor_of_two_of_the_measured_peak() {
        if std::env::var_os(CHILD).is_none() {
            let name = "pipeline::tests::memory_estimate_is_within_a_factor_of_two_of_the_measured_peak";
            let out = std::process::Command::new(std::env::current_exe().unwrap())
                .args(["--exact", name, "--test-threads=1", "--nocapture"])
                .env(CHILD, "1")
                .output()
                .unwrap();
            let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
            assert!(out.status.success() && text.contains("1 passed"), "{text}");
            return;
        }
        use std::sync::Arc;

        use glam::{Quat, UVec3, Vec3};

        use crate::scene::{Transform, Volume};
        let mut scene = crate::test_scenes::homogeneous_cube(320, 240);
        scene.grids = vec![Arc::new(crate::procedural::constant_box(UVec3::splat(32), 0.5).unwrap())];
        let template = scene.volumes[0].clone();
        scene.volumes = (0..64)
            .map(|k| Volume {
                name: format!("box{k}"),
                transform: Transform::centred(
                    Vec3::new((k % 8) as f32 - 3.5, (k / 8) as f32 - 3.5, 0.0) * 0.1,
                    Vec3::splat(1.0),
                    Quat::IDENTITY,
                ),
                grid: 0,
                ..template.clone()
            })
            .collect();
        let settings = SplatSettings { occlusion: None, ..SplatSettings::default() };
        let estimate = memory_estimate(&scene, &settings);
        let base = status("VmRSS:");
        std::fs::write("/proc/self/clear_refs", "5").expect("/proc/self/clear_refs");
        let (image, _) = render_splat(&scene, &settings).unwrap();
        // The scene's grids were loaded before the reset; the estimate counts them.
        let grids: u64 = scene.grids.iter().map(|g| g.len() as u64 * 4).sum();
        let measured = status("VmHWM:").saturating_sub(base) + grids;
        drop(image);
        let ratio = estimate as f64 / measured as f64;
        println!("estimate {estimate} B, measured {measured} B: ratio {ratio:.2}");
        assert!((0.5..=2.0).contains(&ratio), "estimate {estimate} B, measured {measured} B: ratio {ratio:.2}");
    }
}

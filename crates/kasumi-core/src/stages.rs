//! The splat pipeline run incrementally: each stage re-run only when its inputs changed.
//!
//! The core's stages are plain functions over plain data (`kasumi_core::pipeline`): level of
//! detail picks mip levels per instance ([`crate::lod`]), the light pass writes shadow
//! transmittances `Ti` into a [`LitScene`], the view pass shades and sorts the voxels for the
//! camera into a [`SplatStream`], and a compositor blends that stream. [`Stages`] runs those
//! steps, keeps their buffers and compares what each step reads with what it read last time;
//! the viewer, `kasumi render`, `table`, `bench` and engines all call it (one-shot callers
//! through [`crate::pipeline::splat_stream`]):
//!
//! - the **light stage** reads the light positions/directions, the extinction and attenuation
//!   curve of every material, the light-pass settings and the *light levels*. With
//!   [`LightLevels::Separate`] (the default) each instance's light level comes from its
//!   shadow-buffer texel ([`light_pass::texels_at_volumes`], [`Lod::light_level`]), which does
//!   not read the camera, so the light levels are chosen again only when those inputs change.
//!   With [`LightLevels::FollowView`] the automatic shadow texel is the finest cell the view
//!   draws ([`Lod::light_octaves`]) and each instance is lit at the coarser of its texel's
//!   level and its view level, so the light pass models no more than the view shows and
//!   re-runs when the view levels change. The stage does *not* read irradiance or intensity
//!   (the view pass multiplies `Li` in);
//! - the **view stage** reads everything else that is cheap to compare — camera, image size,
//!   lights, materials, ambient, compositing, occlusion culling — and the *view levels*
//!   ([`Lod::level`], from the camera), which it reads `Ti` across
//!   ([`ViewPass::run_with_light`]).
//!
//! So with [`LightLevels::Separate`] a camera move, even one that changes view levels, never
//! re-runs the light pass, and dragging a light re-runs the light pass and then the view;
//! with [`LightLevels::FollowView`] a camera move that changes a view level re-runs both,
//! and a one-shot render lights no finer than it draws. While the user drags the caller
//! may also *hold* the view levels ([`Stages::update`]'s `hold_levels`): the levels chosen
//! at the start of the drag stay (choosing them is a loop over the instances), and on release
//! they are chosen again for the final view. With [`LightLevels::SameAsView`] the light
//! levels are the view levels, and a view-level change re-runs the light pass, as before.
//!
//! Compositing is the caller's ([`crate::compositor`] on the CPU, kasumi-gpu's renderers on a
//! GPU): [`Stages::stream`] is what they draw. All scene-sized buffers (the two levelled copies
//! of the instance list, the lit records, the splat stream) live here and keep their capacity
//! from frame to frame: the levelled copies are rewritten in place (the mip chains are built
//! once per scene), and the [`LitScene`] is rebuilt only when the number of lights or a light
//! level changes.

use std::sync::Arc;
use std::time::Instant;

use glam::Vec3;

use crate::error::ModelError;
use crate::light_pass::{self, LightPassSettings};
use crate::lit::LitScene;
use crate::lod::{LightLevels, Lod, LodSettings};
use crate::merge::{MergeSettings, MergeStats, derived_materials, merge_instances};
use crate::occlusion::OcclusionSettings;
use crate::pipeline::{SplatSettings, StageTimes};
use crate::progress::{NoProgress, Progress};
use crate::refine::{self, RefineCache, RefineSettings, RefineStats};
use crate::scene::{AttenuationCurve, Camera, Light, Material, MaterialKind, Scene, View};
use crate::splat::{Compositing, SplatStream};
use crate::view_pass::{SourcePart, ViewPass};

/// What the light pass reads besides the light levels.
#[derive(Clone, Debug, PartialEq)]
struct LightInputs {
    /// Direction or position per light (their strengths are applied in the view pass).
    geometry: Vec<(bool, Vec3)>,
    /// `γ` and attenuation curve per material (`γ` also caps the levels through `τ`).
    extinction: Vec<(f32, Option<AttenuationCurve>)>,
    settings: LightPassSettings,
}

impl LightInputs {
    fn of(scene: &Scene, settings: &SplatSettings) -> Self {
        let geometry = scene
            .lights
            .iter()
            .map(|l| match *l {
                Light::Directional { direction, .. } => (true, direction),
                Light::Point { position, .. } => (false, position),
            })
            .collect();
        let extinction = scene.materials.iter().map(|m| (m.gamma, m.attenuation.clone())).collect();
        Self { geometry, extinction, settings: settings.light }
    }
}

/// The level-of-detail settings the light levels read: `bias` (the view's) is zeroed for
/// [`LightLevels::Separate`], whose light levels do not depend on it.
fn light_lod(settings: &SplatSettings) -> Option<LodSettings> {
    settings.lod.map(|ls| match ls.light_levels {
        LightLevels::Separate => LodSettings { bias: 0.0, ..ls },
        LightLevels::FollowView | LightLevels::SameAsView => ls,
    })
}

/// What the view pass and compositor read besides the view levels and the light stage.
#[derive(Clone, Debug, PartialEq)]
struct ViewInputs {
    camera: Camera,
    size: [u32; 2],
    lights: Vec<Light>,
    materials: Vec<Material>,
    ambient: Vec3,
    compositing: Compositing,
    occlusion: Option<OcclusionSettings>,
}

impl ViewInputs {
    fn of(scene: &Scene, size: [u32; 2], settings: &SplatSettings) -> Self {
        Self {
            camera: scene.camera,
            size,
            lights: scene.lights.clone(),
            materials: scene.materials.clone(),
            ambient: scene.ambient,
            compositing: settings.compositing,
            occlusion: settings.occlusion,
        }
    }
}

/// Which stages one [`Stages::update`] ran.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StagesRun {
    /// The light pass ran.
    pub light_pass: bool,
    /// The view pass ran (the stream changed).
    pub view: bool,
}

/// Copies into `dst` (a levelled or merged copy of `src`) what the panels and the mouse edit;
/// the volumes and grids stay.
fn copy_edits(dst: &mut Scene, src: &Scene) {
    dst.camera = src.camera;
    dst.lights.clone_from(&src.lights);
    dst.materials.clone_from(&src.materials);
    dst.ambient = src.ambient;
    dst.background = src.background;
    dst.film = src.film;
}

/// A copy of the scene with every volume at a level of its mip chain, rewritten in place: the
/// volumes are copied once (per scene), the grids are the used (template, level) pairs.
#[derive(Debug)]
struct Levelled {
    scene: Scene,
    /// The level of each volume (clamped to its chain).
    levels: Vec<u32>,
    /// The next levels, compared with `levels` before anything is rewritten.
    next: Vec<u32>,
    /// Instances per level.
    per_level: Vec<usize>,
}

impl Levelled {
    /// A copy of `scene`, with no levels chosen yet.
    fn new(scene: &Scene) -> Self {
        Self { scene: scene.clone(), levels: Vec::new(), next: Vec::new(), per_level: Vec::new() }
    }

    /// `slot` holding a copy of `scene`'s instances, made anew for another scene.
    fn of<'a>(slot: &'a mut Option<Self>, scene: &Scene) -> &'a mut Self {
        if slot.as_ref().is_some_and(|l| l.scene.volumes.len() != scene.volumes.len()) {
            *slot = None;
        }
        let levelled = slot.get_or_insert_with(|| Self::new(scene));
        copy_edits(&mut levelled.scene, scene);
        levelled
    }

    /// Puts volume `i` at `level(i)` of the chain of its grid in `fine` (the scene the copy
    /// was made of) with [`Lod::write_levels`]; nothing is rewritten when no level changed.
    /// True when a level changed.
    fn set_levels(&mut self, fine: &Scene, lod: &Lod, settings: &LodSettings, level: impl Fn(usize) -> u32) -> bool {
        self.next.clear();
        self.next.extend((0..fine.volumes.len()).map(|i| lod.clamp_level(fine, i, level(i))));
        if self.next == self.levels {
            return false;
        }
        std::mem::swap(&mut self.next, &mut self.levels);
        self.per_level.resize(settings.max_level as usize + 1, 0);
        lod.write_levels(fine, &mut self.scene, &self.levels, &mut self.per_level);
        true
    }
}

/// The light pass's output and what it was computed from.
#[derive(Debug)]
struct LightState {
    inputs: LightInputs,
    /// What the light levels were chosen with ([`light_lod`]).
    lod: Option<LodSettings>,
    /// Octaves the automatic shadow texel was coarsened by ([`Lod::light_octaves`]; 0 unless
    /// [`LightLevels::FollowView`]).
    octaves: u32,
    lit: LitScene,
}

/// The splat pipeline's buffers and the inputs they were computed from.
#[derive(Debug)]
pub struct Stages {
    /// Mip chains of the scene's grids, and the deepest level they hold.
    lod: Option<(u32, Lod)>,
    /// The scene at the view levels, and the settings and size they were chosen for.
    view_scene: Option<Levelled>,
    held: Option<(LodSettings, [u32; 2])>,
    /// The scene at the light levels.
    light_scene: Option<Levelled>,
    light: Option<LightState>,
    view_pass: ViewPass,
    stream: SplatStream,
    view: Option<View>,
    view_inputs: Option<ViewInputs>,
    times: StageTimes,
    /// The merged scene the stages run on, and what it was merged from.
    merged: Option<(MergeKey, Scene)>,
    /// What the latest merge did (nothing merged without `settings.merge`).
    merge_stats: MergeStats,
    /// The refined scene the stages run on (after merging), and what it was refined for.
    refined: Option<(RefineKey, Scene)>,
    /// What the latest refinement did.
    refine_stats: RefineStats,
    /// What refinement measures once per grid.
    refine_cache: RefineCache,
    /// Voxels of the scene the latest view pass drew.
    drawn_voxels: usize,
}

/// The instances a merged or refined scene was made of: their count, and a fingerprint of
/// their placements and grids (the sum of their coordinates and grid ids).
#[derive(Clone, Debug, PartialEq)]
struct Instances {
    volumes: usize,
    fingerprint: (f64, usize),
}

impl Instances {
    fn of(scene: &Scene) -> Self {
        let placements =
            scene.volumes.iter().map(|v| f64::from(v.transform.translation.element_sum() + v.density_scale)).sum();
        let grids = scene.grids.iter().map(|g| Arc::as_ptr(g) as usize).fold(0, usize::wrapping_add);
        Self { volumes: scene.volumes.len(), fingerprint: (placements, grids) }
    }
}

/// What a merged scene depends on: the instances, the merge settings and the temperature maps
/// (whose colours merged grids hold).
#[derive(Clone, Debug, PartialEq)]
struct MergeKey {
    settings: MergeSettings,
    instances: Instances,
    maps: Vec<Material>,
}

impl MergeKey {
    fn of(scene: &Scene, settings: MergeSettings) -> Self {
        let maps =
            scene.materials.iter().filter(|m| matches!(m.kind, MaterialKind::Temperature { .. })).cloned().collect();
        Self { settings, instances: Instances::of(scene), maps }
    }
}

/// What a refined scene depends on: the instances, the settings and the levels chosen.
#[derive(Clone, Debug, PartialEq)]
struct RefineKey {
    settings: RefineSettings,
    instances: Instances,
    levels: Vec<u32>,
}

impl Stages {
    /// Empty stages; the first [`Self::update`] runs everything.
    #[must_use]
    pub fn new() -> Self {
        Self {
            lod: None,
            view_scene: None,
            held: None,
            light_scene: None,
            light: None,
            view_pass: ViewPass::new(),
            stream: SplatStream::default(),
            view: None,
            view_inputs: None,
            times: StageTimes::default(),
            merged: None,
            merge_stats: MergeStats::default(),
            refined: None,
            refine_stats: RefineStats::default(),
            refine_cache: RefineCache::default(),
            drawn_voxels: 0,
        }
    }

    /// Forgets everything (after opening another scene: the volumes and grids changed).
    pub fn reset(&mut self) {
        self.merged = None;
        self.refined = None;
        self.refine_cache = RefineCache::default();
        self.reset_below_refine();
    }

    /// Forgets everything made of the scene the stages ran on (after a new refinement).
    fn reset_below_refine(&mut self) {
        self.lod = None;
        self.view_scene = None;
        self.held = None;
        self.light_scene = None;
        self.light = None;
        self.view_inputs = None;
        self.view = None;
    }

    /// The mip chains for `settings` (built on first use), or `None` without level of detail.
    fn chains<'a>(
        slot: &'a mut Option<(u32, Lod)>,
        scene: &Scene,
        settings: Option<&LodSettings>,
    ) -> Result<Option<&'a Lod>, ModelError> {
        let Some(settings) = settings else { return Ok(None) };
        if slot.as_ref().is_none_or(|(max, _)| *max != settings.max_level) {
            *slot = Some((settings.max_level, Lod::new(scene, settings)?));
        }
        Ok(slot.as_ref().map(|(_, lod)| lod))
    }

    /// Brings the splat stream up to date with `scene` seen at `size`, running only the stages
    /// whose inputs changed. With `hold_levels` the view levels last chosen for the same
    /// settings and size are kept (while the user drags). The scene must be valid (the caller
    /// validates edits). With `settings.merge` the stages run on the merged scene
    /// ([`crate::merge`]), merged once and kept while the instances and the merge
    /// settings stay; what the panels edit is copied into it every update.
    pub fn update(
        &mut self,
        scene: &Scene,
        size: [u32; 2],
        settings: &SplatSettings,
        hold_levels: bool,
    ) -> Result<StagesRun, ModelError> {
        self.update_reporting(scene, size, settings, hold_levels, &NoProgress)
    }

    /// [`Stages::update`], naming each stage that runs to `progress` (`merge`, `levels`,
    /// `light pass`, `view pass`) and counting the light pass's voxels.
    pub fn update_reporting(
        &mut self,
        scene: &Scene,
        size: [u32; 2],
        settings: &SplatSettings,
        hold_levels: bool,
        progress: &dyn Progress,
    ) -> Result<StagesRun, ModelError> {
        let Some(m) = settings.merge else {
            if self.merged.take().is_some() {
                self.reset();
            }
            self.merge_stats = MergeStats::default();
            return self.update_refined(scene, size, settings, hold_levels, progress, 0);
        };
        let key = MergeKey::of(scene, m);
        let mut merged = match self.merged.take() {
            Some(merged) if merged.0 == key => merged,
            _ => {
                // Other volumes: every buffer below was made for the old ones.
                self.reset();
                progress.stage("merge");
                let (merged, stats) = merge_instances(scene, &m)?;
                self.merge_stats = stats;
                (key, merged)
            }
        };
        copy_edits(&mut merged.1, scene);
        merged.1.materials.extend(derived_materials(&scene.materials));
        // The merged grids are the last volumes of the merged scene.
        let merged_grids = self.merge_stats.groups;
        let ran = self.update_refined(&merged.1, size, settings, hold_levels, progress, merged_grids);
        self.merged = Some(merged);
        ran
    }

    /// The stages on `scene` (merged or not) refined below level 0 ([`crate::refine`]) as
    /// `settings.refine` chooses for the view: the refined scene is kept while the instances,
    /// the settings and the chosen levels stay (and, with `hold_levels`, while the user drags);
    /// another choice starts every later stage afresh. The last `merged_grids` volumes, the
    /// grids merging made, are never refined.
    fn update_refined(
        &mut self,
        scene: &Scene,
        size: [u32; 2],
        settings: &SplatSettings,
        hold_levels: bool,
        progress: &dyn Progress,
        merged_grids: usize,
    ) -> Result<StagesRun, ModelError> {
        let instances = Instances::of(scene);
        let kept = |r: &(RefineKey, Scene), rs: &RefineSettings| r.0.instances == instances && r.0.settings == *rs;
        let chosen = match settings.refine {
            Some(rs) if hold_levels && self.refined.as_ref().is_some_and(|r| kept(r, &rs)) => {
                self.refined.as_ref().map(|r| (rs, r.0.levels.clone(), self.refine_stats.over_budget))
            }
            Some(rs) => {
                rs.validate()?;
                let view = scene.camera.view(size[0], size[1]);
                let first_merged = scene.volumes.len() - merged_grids;
                let (levels, over) = refine::choose(scene, &view, &rs, &mut self.refine_cache, |i| i < first_merged);
                Some((rs, levels, over))
            }
            None => None,
        };
        let over_budget = chosen.as_ref().map_or(0, |c| c.2);
        let Some((rs, levels, over)) = chosen.filter(|(_, levels, _)| levels.iter().any(|&l| l > 0)) else {
            if self.refined.take().is_some() {
                self.reset_below_refine();
            }
            self.refine_stats = RefineStats { over_budget, ..RefineStats::default() };
            return self.update_scene(scene, size, settings, hold_levels, progress);
        };
        let key = RefineKey { settings: rs, instances, levels };
        let mut refined = match self.refined.take() {
            Some(refined) if refined.0 == key => refined,
            _ => {
                self.reset_below_refine();
                progress.stage("refine");
                let (refined, stats) = refine::refine(scene, &key.levels, over)?;
                self.refine_stats = stats;
                (key, refined)
            }
        };
        copy_edits(&mut refined.1, scene);
        let ran = self.update_scene(&refined.1, size, settings, hold_levels, progress);
        self.refined = Some(refined);
        ran
    }

    fn update_scene(
        &mut self,
        scene: &Scene,
        size: [u32; 2],
        settings: &SplatSettings,
        hold_levels: bool,
        progress: &dyn Progress,
    ) -> Result<StagesRun, ModelError> {
        let mut ran = StagesRun::default();
        let view = scene.camera.view(size[0], size[1]);
        if settings.lod.is_some() {
            progress.stage("levels");
        }
        let lod = Self::chains(&mut self.lod, scene, settings.lod.as_ref())?;
        let levels = lod.zip(settings.lod.as_ref());
        if levels.is_none() {
            self.view_scene = None;
            self.light_scene = None;
            self.held = None;
        }

        // View levels: from the camera, unless held.
        let t = Instant::now();
        let mut view_levels_changed = false;
        if let Some((lod, ls)) = levels {
            let levelled = Levelled::of(&mut self.view_scene, scene);
            let held = hold_levels && !levelled.levels.is_empty() && self.held == Some((*ls, size));
            if !held {
                view_levels_changed = levelled.set_levels(scene, lod, ls, |i| lod.level(scene, &view, ls, i));
                self.held = Some((*ls, size));
            }
        }
        let view_levels_seconds = t.elapsed().as_secs_f64();

        // Light levels and the light pass.
        let t = Instant::now();
        let inputs = LightInputs::of(scene, settings);
        let light_lod = light_lod(settings);
        let same_inputs = self.light.as_ref().is_some_and(|l| l.inputs == inputs);
        let same_lod = self.light.as_ref().is_some_and(|l| l.lod == light_lod);
        let mut light_levels_changed = false;
        let last_octaves = self.light.as_ref().map(|l| l.octaves);
        let mut octaves = 0;
        if let Some((lod, ls)) = levels {
            let fresh = self.light_scene.is_none();
            let view_levels = self.view_scene.as_ref().map_or(&[][..], |v| &v.levels);
            let light_scene = Levelled::of(&mut self.light_scene, scene);
            match ls.light_levels {
                LightLevels::FollowView => {
                    // The shadow texel and each light level follow what the view draws.
                    octaves = lod.light_octaves(scene, view_levels, ls.max_level);
                    if !same_inputs || !same_lod || fresh || view_levels_changed || last_octaves != Some(octaves) {
                        let texels = light_pass::texels_at_volumes(scene, &settings.light.coarsened(octaves))?;
                        light_levels_changed = light_scene.set_levels(scene, lod, ls, |i| {
                            lod.light_level(scene, ls, texels[i], i).max(view_levels[i])
                        });
                    }
                }
                LightLevels::Separate => {
                    if !same_inputs || !same_lod || fresh {
                        let texels = light_pass::texels_at_volumes(scene, &settings.light)?;
                        light_levels_changed =
                            light_scene.set_levels(scene, lod, ls, |i| lod.light_level(scene, ls, texels[i], i));
                    }
                }
                LightLevels::SameAsView => {
                    light_levels_changed = light_scene.set_levels(scene, lod, ls, |i| view_levels[i]);
                }
            }
        }
        // A change of the level-of-detail settings alone (entering or leaving a drag's
        // interactive frames) re-runs the pass only if it changed a light level.
        let lod_toggled = self.light.as_ref().is_some_and(|l| l.lod.is_some() != light_lod.is_some());
        let octaves_changed = last_octaves.is_some_and(|last| last != octaves);
        if !same_inputs || light_levels_changed || lod_toggled || octaves_changed {
            let light_scene = self.light_scene.as_ref().map_or(scene, |l| &l.scene);
            let light_settings = match levels {
                // As `pipeline::light_stage`: coarser light levels keep the buffer's texel.
                Some((_, ls)) if ls.light_levels != LightLevels::SameAsView => {
                    settings.light.coarsened(octaves).for_coarser(scene, light_scene)
                }
                _ => settings.light,
            };
            // The records follow the light scene's grids and the number of lights.
            let mut lit = match self.light.take() {
                Some(l) if !light_levels_changed && !lod_toggled && l.lit.light_count() == scene.lights.len() => l.lit,
                _ => LitScene::new(light_scene),
            };
            // On failure `lit` is dropped, so the next update starts from fresh records.
            progress.stage("light pass");
            light_pass::run_reporting(light_scene, &light_settings, &mut lit, progress)?;
            self.light = Some(LightState { inputs, lod: light_lod, octaves, lit });
            self.times.light_pass = t.elapsed().as_secs_f64();
            ran.light_pass = true;
        }
        let Some(light) = self.light.as_mut() else { return Ok(ran) };
        light.lod = light_lod;
        let light = &*light;

        // The view pass.
        let view_inputs = ViewInputs::of(scene, size, settings);
        if ran.light_pass || view_levels_changed || self.view_inputs.as_ref() != Some(&view_inputs) {
            let t = Instant::now();
            progress.stage("view pass");
            let view_scene = self.view_scene.as_ref().map_or(scene, |l| &l.scene);
            let light_scene = self.light_scene.as_ref().map_or(scene, |l| &l.scene);
            self.view_pass.set_occlusion(settings.occlusion);
            self.view_pass.run_with_light(view_scene, light_scene, &light.lit, &view, &mut self.stream);
            self.drawn_voxels = view_scene.voxel_count();
            // Choosing the view levels counts as view-pass time.
            self.times.view_pass = view_levels_seconds + t.elapsed().as_secs_f64();
            self.view_inputs = Some(view_inputs);
            self.view = Some(view);
            ran.view = true;
        }
        Ok(ran)
    }

    /// The latest stream with only `part` of the source shaded, into `out`: the same splats,
    /// order and opacities as [`Self::stream`] (the view pass runs again on the latest
    /// update's levels and light records; [`crate::view_pass::SourcePart`]), so composited
    /// images of the parts add up to the image. `scene` is the latest update's. `false`
    /// before the first update.
    pub fn part_stream(&mut self, scene: &Scene, part: SourcePart, out: &mut SplatStream) -> bool {
        let (Some(view), Some(light)) = (self.view.as_ref(), self.light.as_ref()) else { return false };
        let scene = match (&self.refined, &self.merged) {
            (Some((_, refined)), _) => refined,
            (None, Some((_, merged))) => merged,
            (None, None) => scene,
        };
        let view_scene = self.view_scene.as_ref().map_or(scene, |l| &l.scene);
        let light_scene = self.light_scene.as_ref().map_or(scene, |l| &l.scene);
        self.view_pass.set_part(part);
        self.view_pass.run_with_light(view_scene, light_scene, &light.lit, view, out);
        self.view_pass.set_part(SourcePart::All);
        true
    }

    /// The latest splat stream (back to front) and the view it was made for; `None` before the
    /// first update.
    #[must_use]
    pub fn stream(&self) -> Option<(&View, &SplatStream)> {
        self.view.as_ref().map(|v| (v, &self.stream))
    }

    /// Seconds each stage took the last time it ran (`composite`: what the caller recorded
    /// with [`Self::set_composite_time`]).
    #[must_use]
    pub fn times(&self) -> StageTimes {
        self.times
    }

    /// Records the time of the caller's compositing.
    pub fn set_composite_time(&mut self, seconds: f64) {
        self.times.composite = seconds;
    }

    /// The compositing of the latest stream (the settings' blending).
    #[must_use]
    pub fn compositing(&self) -> Compositing {
        self.view_inputs.as_ref().map_or(Compositing::Physical, |v| v.compositing)
    }

    /// The latest view and stream, taken out of the stages (`None` before the first update).
    #[must_use]
    pub fn into_stream(self) -> Option<(View, SplatStream)> {
        let stream = self.stream;
        self.view.map(|v| (v, stream))
    }

    /// What the latest merge did (nothing without `settings.merge`).
    #[must_use]
    pub fn merge_stats(&self) -> MergeStats {
        self.merge_stats
    }

    /// What the latest refinement below level 0 did (nothing without `settings.refine`).
    #[must_use]
    pub fn refine_stats(&self) -> &RefineStats {
        &self.refine_stats
    }

    /// Octaves the light pass's automatic shadow texel is coarser than the finest stored cell
    /// ([`Lod::light_octaves`]; 0 before the first update, without level of detail and unless
    /// [`LightLevels::FollowView`]).
    #[must_use]
    pub fn light_octaves(&self) -> u32 {
        self.light.as_ref().map_or(0, |l| l.octaves)
    }

    /// Voxels the latest view pass left out as occluded (0 with culling off).
    #[must_use]
    pub fn occluded(&self) -> usize {
        self.view_pass.occluded()
    }

    /// Volumes the latest view pass left out whole as occluded, before shading (0 with culling
    /// off).
    #[must_use]
    pub fn occluded_volumes(&self) -> usize {
        self.view_pass.occluded_volumes()
    }

    /// Voxels the latest view pass left out as occluded before shading them (part of
    /// [`Self::occluded`]).
    #[must_use]
    pub fn occluded_unshaded(&self) -> usize {
        self.view_pass.occluded_unshaded()
    }

    /// Voxels of the scene the latest view pass drew: every instance at its view level (the
    /// merged scene's, with merging).
    #[must_use]
    pub fn drawn_voxels(&self) -> usize {
        self.drawn_voxels
    }

    /// Number of splats in the latest view.
    #[must_use]
    pub fn splat_count(&self) -> usize {
        self.stream.splats.len()
    }

    /// Instances per level of detail in the latest view levels (empty without level of detail).
    #[must_use]
    pub fn instances_per_level(&self) -> &[usize] {
        self.view_scene.as_ref().map_or(&[], |v| &v.per_level)
    }

    /// Instances per level of detail in the latest light levels (empty without level of detail).
    #[must_use]
    pub fn instances_per_light_level(&self) -> &[usize] {
        self.light_scene.as_ref().map_or(&[], |v| &v.per_level)
    }
}

impl Default for Stages {
    fn default() -> Self {
        Self::new()
    }
}

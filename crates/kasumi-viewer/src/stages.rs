//! The splat pipeline as the viewer drives it: each stage re-run only when its inputs changed.
//!
//! The core's stages are plain functions over plain data (`kasumi_core::pipeline`): level of
//! detail picks mip levels per instance ([`kasumi_core::lod`]), the light pass writes shadow
//! transmittances `Ti` into a [`LitScene`], the view pass shades and sorts the voxels for the
//! camera into a [`SplatStream`], and a compositor blends that stream. The viewer runs the
//! same steps as [`kasumi_core::pipeline::light_stage`] and [`kasumi_core::pipeline::view_stage`]
//! (so its image is theirs, tested), but keeps their buffers and compares what each step reads
//! with what it read last time:
//!
//! - the **light stage** reads the light positions/directions, the extinction and attenuation
//!   curve of every material, the light-pass settings and the *light levels*. With
//!   [`LightLevels::Separate`] (the default) each instance's light level comes from its
//!   shadow-buffer texel ([`light_pass::texels_at_volumes`], [`Lod::light_level`]), which does
//!   not read the camera, so the light levels are chosen again only when those inputs change.
//!   The stage does *not* read irradiance or intensity (the view pass multiplies `Li` in);
//! - the **view stage** reads everything else that is cheap to compare — camera, image size,
//!   lights, materials, ambient, compositing, occlusion culling — and the *view levels*
//!   ([`Lod::level`], from the camera), which it reads `Ti` across
//!   ([`ViewPass::run_with_light`]).
//!
//! So a camera move, even one that changes view levels, never re-runs the light pass, and
//! dragging a light re-runs the light pass and then the view. While the user drags the caller
//! may also *hold* the view levels ([`SplatStages::update`]'s `hold_levels`): the levels chosen
//! at the start of the drag stay (choosing them is a loop over the instances), and on release
//! they are chosen again for the final view. With [`LightLevels::SameAsView`] the light
//! levels are the view levels, and a view-level change re-runs the light pass, as before.
//!
//! Compositing is the caller's: the window draws [`SplatStages::stream`] on egui's own device
//! ([`crate::gpu_view`]), with no image on the CPU side. [`SplatStages::composite`] blends it
//! into an [`Image`] when one is needed (the CPU fallback, the reference comparison, "save
//! image") with a [`Compositor`]: the CPU one, or kasumi-gpu's headless renderer with a
//! read-back. All scene-sized buffers (the two levelled copies of the instance list, the lit
//! records, the splat stream, the compositor's bins, the image) live here and keep their
//! capacity from frame to frame: the levelled copies are rewritten in place (the mip chains are
//! built once per scene), and the [`LitScene`] is rebuilt only when the number of lights or a
//! light level changes.

use std::fmt;
use std::sync::Arc;
use std::time::Instant;

use glam::Vec3;
use kasumi_core::compositor::CpuCompositor;
use kasumi_core::light_pass::{self, LightPassSettings};
use kasumi_core::lit::LitScene;
use kasumi_core::lod::{LightLevels, Lod, LodSettings};
use kasumi_core::merge::{MergeSettings, merge_instances};
use kasumi_core::occlusion::OcclusionSettings;
use kasumi_core::pipeline::{SplatSettings, StageTimes};
use kasumi_core::scene::{AttenuationCurve, Camera, Light, Material, View};
use kasumi_core::splat::{Compositing, SplatStream};
use kasumi_core::view_pass::ViewPass;
use kasumi_core::{Image, ModelError, Scene};
use kasumi_gpu::{AdapterRequest, GpuContext, GpuError, HeadlessRenderer};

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
        LightLevels::SameAsView => ls,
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
    /// was made of), as [`Lod::apply`] and [`Lod::apply_light`] do: grids in the order of first
    /// use, shared by the instances at the same (template, level). True when a level changed.
    fn set_levels(&mut self, fine: &Scene, lod: &Lod, settings: &LodSettings, level: impl Fn(usize) -> u32) -> bool {
        let top = |i: usize| lod.chain(fine.volumes[i].grid).levels().len() as u32 - 1;
        self.next.clear();
        self.next.extend((0..fine.volumes.len()).map(|i| level(i).min(top(i))));
        if self.next == self.levels {
            return false;
        }
        std::mem::swap(&mut self.next, &mut self.levels);
        self.per_level.clear();
        self.per_level.resize(settings.max_level as usize + 1, 0);
        let mut slot: Vec<Vec<Option<usize>>> =
            fine.grids.iter().enumerate().map(|(g, _)| vec![None; lod.chain(g).levels().len()]).collect();
        let s = &mut self.scene;
        s.grids.clear();
        for (i, &level) in self.levels.iter().enumerate() {
            let (g, level) = (fine.volumes[i].grid, level as usize);
            self.per_level[level] += 1;
            s.volumes[i].grid = *slot[g][level].get_or_insert_with(|| {
                s.grids.push(lod.chain(g).levels()[level].clone());
                s.grids.len() - 1
            });
        }
        true
    }
}

/// The light pass's output and what it was computed from.
#[derive(Debug)]
struct LightState {
    inputs: LightInputs,
    /// What the light levels were chosen with ([`light_lod`]).
    lod: Option<LodSettings>,
    lit: LitScene,
}

/// The splat pipeline's buffers and the inputs they were computed from.
#[derive(Debug)]
pub struct SplatStages {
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
    compositor: Compositor,
    image: Image,
    /// The image shows the current stream.
    image_fresh: bool,
    view_inputs: Option<ViewInputs>,
    times: StageTimes,
    /// The merged scene the stages run on, and what it was merged from.
    merged: Option<(MergeKey, Scene)>,
}

/// What a merged scene depends on: the instances (their count, placements and grids) and the
/// merge settings.
#[derive(Clone, Debug, PartialEq)]
struct MergeKey {
    settings: MergeSettings,
    volumes: usize,
    /// A fingerprint of the placements and grids: the sum of their coordinates and grid ids.
    fingerprint: (f64, usize),
}

impl MergeKey {
    fn of(scene: &Scene, settings: MergeSettings) -> Self {
        let placements =
            scene.volumes.iter().map(|v| f64::from(v.transform.translation.element_sum() + v.density_scale)).sum();
        let grids = scene.grids.iter().map(|g| Arc::as_ptr(g) as usize).fold(0, usize::wrapping_add);
        Self { settings, volumes: scene.volumes.len(), fingerprint: (placements, grids) }
    }
}

impl SplatStages {
    /// Empty stages; [`Self::composite`] blends with `compositor`. The first [`Self::update`]
    /// runs everything.
    #[must_use]
    pub fn new(compositor: Compositor) -> Self {
        Self {
            lod: None,
            view_scene: None,
            held: None,
            light_scene: None,
            light: None,
            view_pass: ViewPass::new(),
            stream: SplatStream::default(),
            view: None,
            compositor,
            image: Image::new(0, 0),
            image_fresh: false,
            view_inputs: None,
            times: StageTimes::default(),
            merged: None,
        }
    }

    /// Forgets everything (after opening another scene: the volumes and grids changed).
    pub fn reset(&mut self) {
        self.merged = None;
        self.lod = None;
        self.view_scene = None;
        self.held = None;
        self.light_scene = None;
        self.light = None;
        self.view_inputs = None;
        self.view = None;
        self.image_fresh = false;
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
    /// ([`kasumi_core::merge`]), merged once and kept while the instances and the merge
    /// settings stay; what the panels edit is copied into it every update.
    pub fn update(
        &mut self,
        scene: &Scene,
        size: [u32; 2],
        settings: &SplatSettings,
        hold_levels: bool,
    ) -> Result<StagesRun, StageError> {
        let Some(m) = settings.merge else {
            if self.merged.take().is_some() {
                self.reset();
            }
            return self.update_scene(scene, size, settings, hold_levels);
        };
        let key = MergeKey::of(scene, m);
        let mut merged = match self.merged.take() {
            Some(merged) if merged.0 == key => merged,
            _ => {
                // Other volumes: every buffer below was made for the old ones.
                self.reset();
                (key, merge_instances(scene, &m)?.0)
            }
        };
        copy_edits(&mut merged.1, scene);
        let ran = self.update_scene(&merged.1, size, settings, hold_levels);
        self.merged = Some(merged);
        ran
    }

    fn update_scene(
        &mut self,
        scene: &Scene,
        size: [u32; 2],
        settings: &SplatSettings,
        hold_levels: bool,
    ) -> Result<StagesRun, StageError> {
        let mut ran = StagesRun::default();
        let view = scene.camera.view(size[0], size[1]);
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
        if let Some((lod, ls)) = levels {
            let fresh = self.light_scene.is_none();
            let light_scene = Levelled::of(&mut self.light_scene, scene);
            match ls.light_levels {
                LightLevels::Separate => {
                    if !same_inputs || !same_lod || fresh {
                        let texels = light_pass::texels_at_volumes(scene, &settings.light)?;
                        light_levels_changed =
                            light_scene.set_levels(scene, lod, ls, |i| lod.light_level(scene, ls, texels[i], i));
                    }
                }
                LightLevels::SameAsView => {
                    let view_levels = self.view_scene.as_ref().map_or(&[][..], |v| &v.levels);
                    light_levels_changed = light_scene.set_levels(scene, lod, ls, |i| view_levels[i]);
                }
            }
        }
        // A change of the level-of-detail settings alone (entering or leaving a drag's
        // interactive frames) re-runs the pass only if it changed a light level.
        let lod_toggled = self.light.as_ref().is_some_and(|l| l.lod.is_some() != light_lod.is_some());
        if !same_inputs || light_levels_changed || lod_toggled {
            let light_scene = self.light_scene.as_ref().map_or(scene, |l| &l.scene);
            let light_settings = match levels {
                // As `pipeline::light_stage`: coarser light levels keep the buffer's texel.
                Some((_, ls)) if ls.light_levels == LightLevels::Separate => {
                    settings.light.for_coarser(scene, light_scene)
                }
                _ => settings.light,
            };
            // The records follow the light scene's grids and the number of lights.
            let mut lit = match self.light.take() {
                Some(l) if !light_levels_changed && !lod_toggled && l.lit.light_count() == scene.lights.len() => l.lit,
                _ => LitScene::new(light_scene),
            };
            // On failure `lit` is dropped, so the next update starts from fresh records.
            light_pass::run(light_scene, &light_settings, &mut lit)?;
            self.light = Some(LightState { inputs, lod: light_lod, lit });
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
            let view_scene = self.view_scene.as_ref().map_or(scene, |l| &l.scene);
            let light_scene = self.light_scene.as_ref().map_or(scene, |l| &l.scene);
            self.view_pass.set_occlusion(settings.occlusion);
            self.view_pass.run_with_light(view_scene, light_scene, &light.lit, &view, &mut self.stream);
            // Choosing the view levels counts as view-pass time.
            self.times.view_pass = view_levels_seconds + t.elapsed().as_secs_f64();
            self.view_inputs = Some(view_inputs);
            self.view = Some(view);
            self.image_fresh = false;
            ran.view = true;
        }
        Ok(ran)
    }

    /// The latest splat stream (back to front) and the view it was made for; `None` before the
    /// first update.
    #[must_use]
    pub fn stream(&self) -> Option<(&View, &SplatStream)> {
        self.view.as_ref().map(|v| (v, &self.stream))
    }

    /// Blends the latest stream into the image with the [`Compositor`] unless the image already
    /// shows it; the image is premultiplied radiance without the background.
    pub fn composite(&mut self) -> Result<&Image, StageError> {
        let (Some(view), false) = (&self.view, self.image_fresh) else { return Ok(&self.image) };
        let compositing = self.view_inputs.as_ref().map_or(Compositing::Physical, |v| v.compositing);
        let t = Instant::now();
        match &mut self.compositor {
            Compositor::Cpu(c) => c.composite(view, &self.stream, compositing, &mut self.image),
            Compositor::Gpu(r) => self.image = r.render(view, &self.stream, compositing)?,
        }
        self.times.composite = t.elapsed().as_secs_f64();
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
        self.times
    }

    /// Records the time of compositing done by the caller (the GPU view).
    pub fn set_composite_time(&mut self, seconds: f64) {
        self.times.composite = seconds;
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

//! Export a kasumi [`Scene`] to a Mitsuba 3 scene file with `.vol` grids beside it.
//!
//! Mitsuba 3 (Jakob et al., <https://mitsuba.readthedocs.io>) with the `volpath` integrator at
//! `max_depth = 2` computes single scattering in heterogeneous media: exactly the subset of
//! kasumi's model named in docs/model.md §2.3 (phase media, directional lights, no ambient, no
//! emission, no attenuation curve, black background). This module writes that subset, and says
//! in [`Export::warnings`] what it had to leave out or substitute; nothing is dropped silently.
//!
//! ## How the conventions are matched (each checked against Mitsuba 3.9.1)
//!
//! - **Grids.** kasumi's density is the trilinear interpolation of cell-centred values padded
//!   with one cell of zeros. Mitsuba's `gridvolume` interpolates cell-centred values over
//!   `[0,1]³` of its own `to_world` and clamps to the edge. Padding the grid with one zero cell
//!   on every side and growing its box by one cell gives the same field everywhere: inside, the
//!   same cells; in the outer half of the added cell, zero either way.
//! - **Media.** `heterogeneous` with `sigma_t` = the padded density, `scale` = `γ·density_scale`,
//!   the constant `albedo` Λ, inside a `cube` (which spans `[−1,1]³`) with a `null` BSDF, sized to
//!   the field's support (the box grown by half a cell). A camera inside a medium gets it as the
//!   sensor's `medium`.
//! - **Phases.** `isotropic`, `rayleigh` (`3/16π·(1 + cos²θ)`, as kasumi's), `hg` (g > 0
//!   forward, as kasumi's) and `blendphase`, whose `weight` 0 selects the first nested phase
//!   (ordered by name), 1 the second: kasumi's `w·Rayleigh + (1 − w)·HG(g)` becomes
//!   `blendphase(weight = 1 − w, phase_0 = rayleigh, phase_1 = hg)`.
//! - **Lights.** `directional` takes the direction light travels and an RGB `irradiance`, as
//!   kasumi's does; `point` takes an RGB `intensity` with the same `I/r²` falloff.
//! - **Camera.** `perspective` with `fov_axis = "y"` (kasumi's field of view is the full
//!   vertical one), a `lookat` transform (Mitsuba's image is not mirrored against kasumi's
//!   `right = forward × up`), and a `box` reconstruction filter: the pixel value is the average
//!   over the pixel's square, as in kasumi. Orthographic cameras map to `orthographic`, whose
//!   local `[−1,1]` spans the image width.
//!
//! ## Overlapping volumes
//!
//! Mitsuba's volumetric path tracer follows one medium at a time, so media whose boundary boxes
//! overlap cannot be nested. Each connected group of overlapping volumes is baked into one grid:
//! `σt = Σk γk·ρk`, albedo `Σk σs,k / σt` (RGB) and, per phase lobe, the weight
//! `Σk σ̄s,k·wk,lobe / Σk σ̄s,k` (σ̄s the mean of the RGB channels), written as a chain of
//! `blendphase`s with gridded weights. The baked lattice takes the first volume's rotation and the
//! finest cell size of the group; when every volume of the group sits on that lattice (same
//! rotation, same cell size, offsets in whole cells) σt is reproduced exactly, otherwise it is
//! resampled. Mitsuba interpolates albedo and σt separately, so σs is exact only where the
//! albedo is uniform. [`Bake`] states both errors, measured at the baked lattice's cell corners
//! (where trilinear resampling errs most) against the exact sums; a group whose lattice would
//! exceed [`ExportOptions::max_baked_cells`] is refused with the reason.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use glam::{IVec3, Mat4, UVec3, Vec3};
use kasumi_core::ModelError;
use kasumi_core::io::vol::{VolError, VolGrid};
use kasumi_core::scene::volume::trilinear;
use kasumi_core::scene::{Aabb, Light, Material, MaterialKind, Phase, Projection, Scene, Transform, Volume};
use thiserror::Error;

/// Why a scene could not be exported.
#[derive(Debug, Error)]
pub enum MitsubaError {
    /// The scene itself is invalid.
    #[error("invalid scene: {0}")]
    Scene(#[from] ModelError),
    /// A `.vol` grid could not be written.
    #[error(transparent)]
    Vol(#[from] VolError),
    /// The scene file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Something in the scene has no faithful Mitsuba equivalent and cannot be approximated.
    #[error("cannot export to Mitsuba: {0}")]
    Refused(String),
}

/// Export settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExportOptions {
    /// Samples per pixel written into the scene's sampler (a renderer may override it).
    pub spp: u32,
    /// `volpath`'s `max_depth`; 2 is single scattering, kasumi's model.
    pub max_depth: u32,
    /// Largest baked grid, in cells, before a group of overlapping volumes is refused.
    pub max_baked_cells: u64,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self { spp: 256, max_depth: 2, max_baked_cells: 1 << 24 }
    }
}

/// How a group of overlapping volumes was baked into one grid, and what that cost.
#[derive(Clone, Debug, PartialEq)]
pub struct Bake {
    /// Names of the volumes baked together.
    pub volumes: Vec<String>,
    /// Cells of the baked grid (including its one-cell zero border).
    pub dims: UVec3,
    /// True when every volume sits on the baked lattice, so σt is reproduced exactly.
    pub lattice_exact: bool,
    /// `‖σt,baked − σt‖₂ / ‖σt‖₂` at the baked lattice's cell corners.
    pub sigma_t_rel_l2: f64,
    /// The same for σs (RGB), with Mitsuba's product of separately interpolated σt and albedo.
    pub sigma_s_rel_l2: f64,
}

impl std::fmt::Display for Bake {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "baked {} into one {}×{}×{} grid ({}): resampling error relL2 σt {:.2e}, σs {:.2e}",
            name_list(&self.volumes),
            self.dims.x,
            self.dims.y,
            self.dims.z,
            if self.lattice_exact { "all on one lattice" } else { "resampled" },
            self.sigma_t_rel_l2,
            self.sigma_s_rel_l2
        )
    }
}

/// An exported scene: the XML text, the grids it refers to, and what could not be expressed.
#[derive(Clone, Debug, PartialEq)]
pub struct Export {
    /// The Mitsuba 3 scene file.
    pub xml: String,
    /// `.vol` grids, by file name relative to the scene file.
    pub grids: Vec<(String, VolGrid)>,
    /// Everything the export dropped or substituted, one sentence each.
    pub warnings: Vec<String>,
    /// One entry per group of overlapping volumes baked into one grid.
    pub bakes: Vec<Bake>,
}

impl Export {
    /// Writes the scene file to `xml_path` and the grids beside it. When a write fails, the
    /// files already written are removed: a partial export would look like a whole one.
    pub fn write(&self, xml_path: &Path) -> Result<(), MitsubaError> {
        let dir = xml_path.parent().unwrap_or(Path::new(""));
        let mut written = Vec::new();
        let result = self
            .grids
            .iter()
            .try_for_each(|(name, grid)| write_file(&dir.join(name), &grid.to_bytes(), &mut written))
            .and_then(|()| write_file(xml_path, self.xml.as_bytes(), &mut written));
        if result.is_err() {
            for path in &written {
                // Best effort: the write's own error is the one to report.
                let _ = std::fs::remove_file(path);
            }
        }
        result
    }
}

/// Writes `bytes` to `path`, adding it to `written` as soon as it is created (a failure after
/// that leaves a partial file to remove).
fn write_file(path: &Path, bytes: &[u8], written: &mut Vec<PathBuf>) -> Result<(), MitsubaError> {
    let io = |source| MitsubaError::Io { path: path.to_owned(), source };
    let mut file = std::fs::File::create(path).map_err(io)?;
    written.push(path.to_owned());
    std::io::Write::write_all(&mut file, bytes).map_err(io)
}

/// Builds the export of `scene` and writes it to `xml_path`, grids beside it named after the
/// file's stem.
pub fn export(scene: &Scene, xml_path: &Path, options: &ExportOptions) -> Result<Export, MitsubaError> {
    let stem = xml_path.file_stem().and_then(|s| s.to_str()).unwrap_or("scene");
    let e = build(scene, stem, options)?;
    e.write(xml_path)?;
    Ok(e)
}

/// Builds the Mitsuba 3 scene for `scene`; grid files are named `{stem}_….vol`.
pub fn build(scene: &Scene, stem: &str, options: &ExportOptions) -> Result<Export, MitsubaError> {
    scene.validate()?;
    let mut out = Builder { stem, grids: Vec::new(), warnings: Vec::new(), bakes: Vec::new(), media: Vec::new() };
    out.scene_warnings(scene);
    out.material_warnings(scene);
    let members: Vec<Member> =
        scene.volumes.iter().enumerate().filter_map(|(i, v)| Builder::member(scene, i, v)).collect();
    for group in overlap_groups(&members) {
        match group.as_slice() {
            [one] => out.single(scene, &members[*one]),
            many => {
                let group: Vec<&Member> = many.iter().map(|&k| &members[k]).collect();
                out.bake(scene, &group, options)?;
            }
        }
    }
    let xml = out.xml(scene, options);
    Ok(Export { xml, grids: out.grids, warnings: out.warnings, bakes: out.bakes })
}

/// One phase lobe Mitsuba has as a plugin.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Lobe {
    Isotropic,
    Rayleigh,
    Hg(f32),
}

impl Lobe {
    /// The plugin element; `attr` is its name attribute (or empty).
    fn xml(self, attr: &str) -> String {
        match self {
            Self::Isotropic => format!(r#"<phase type="isotropic"{attr}/>"#),
            Self::Rayleigh => format!(r#"<phase type="rayleigh"{attr}/>"#),
            Self::Hg(g) => format!(r#"<phase type="hg"{attr}><float name="g" value="{g}"/></phase>"#),
        }
    }
}

/// The lobes of a phase function with their weights (summing to 1), zero weights left out.
fn lobes(phase: &Phase) -> Vec<(Lobe, f32)> {
    let all = match *phase {
        Phase::Isotropic => vec![(Lobe::Isotropic, 1.0)],
        Phase::Rayleigh => vec![(Lobe::Rayleigh, 1.0)],
        Phase::HenyeyGreenstein { g } => vec![(Lobe::Hg(g), 1.0)],
        Phase::RayleighHg { rayleigh_weight: w, g } => vec![(Lobe::Rayleigh, w), (Lobe::Hg(g), 1.0 - w)],
    };
    all.into_iter().filter(|&(_, w)| w > 0.0).collect()
}

/// A volume as the exporter sees it: what it contributes to σt, σs and the phase.
struct Member {
    index: usize,
    /// `γ·density_scale`: σt per unit grid value.
    sigma_per_value: f32,
    /// Λ (zero for materials exported as absorbing only).
    albedo: Vec3,
    lobes: Vec<(Lobe, f32)>,
    transform: Transform,
    dims: UVec3,
}

impl Member {
    /// The support box (grown by half a cell) as centre, unit axes and half sizes.
    fn support(&self) -> Obb {
        let half = 0.5 * self.transform.scale * (1.0 + 1.0 / self.dims.as_vec3());
        let r = self.transform.rotation;
        Obb { centre: self.transform.to_world(Vec3::splat(0.5)), axes: [r * Vec3::X, r * Vec3::Y, r * Vec3::Z], half }
    }
}

/// An oriented box.
struct Obb {
    centre: Vec3,
    axes: [Vec3; 3],
    half: Vec3,
}

impl Obb {
    fn radius_along(&self, n: Vec3) -> f32 {
        (0..3).map(|i| self.half[i] * self.axes[i].dot(n).abs()).sum()
    }

    /// Separating-axis test (Gottschalk et al. 1996, "OBBTree"); boxes that touch count as
    /// overlapping, since Mitsuba cannot tell which medium a ray enters on a shared face.
    fn overlaps(&self, o: &Self) -> bool {
        let d = o.centre - self.centre;
        let tol = 1e-5 * (self.half.max_element() + o.half.max_element());
        let mut axes: Vec<Vec3> = self.axes.iter().chain(&o.axes).copied().collect();
        for a in &self.axes {
            for b in &o.axes {
                let c = a.cross(*b);
                if c.length_squared() > 1e-10 {
                    axes.push(c.normalize());
                }
            }
        }
        axes.iter().all(|&n| d.dot(n).abs() <= self.radius_along(n) + o.radius_along(n) + tol)
    }
}

/// Connected groups of members whose support boxes overlap, each in scene order.
///
/// Sweep and prune along x (pairs whose world bounds overlap), then the exact box test only for
/// pairs not already known to share a group: near-linear for scattered volumes, and bounded by
/// the number of overlapping bounds for a dense cloud of particles.
fn overlap_groups(members: &[Member]) -> Vec<Vec<usize>> {
    fn find(root: &mut [usize], mut i: usize) -> usize {
        while root[i] != i {
            root[i] = root[root[i]];
            i = root[i];
        }
        i
    }
    let boxes: Vec<Obb> = members.iter().map(Member::support).collect();
    let bounds: Vec<(Vec3, Vec3)> = boxes
        .iter()
        .map(|b| {
            let r = Vec3::new(b.radius_along(Vec3::X), b.radius_along(Vec3::Y), b.radius_along(Vec3::Z)) * (1.0 + 1e-4);
            (b.centre - r, b.centre + r)
        })
        .collect();
    let mut order: Vec<usize> = (0..boxes.len()).collect();
    order.sort_by(|&a, &b| bounds[a].0.x.total_cmp(&bounds[b].0.x));
    let mut root: Vec<usize> = (0..members.len()).collect();
    for (k, &a) in order.iter().enumerate() {
        for &b in &order[k + 1..] {
            if bounds[b].0.x > bounds[a].1.x {
                break;
            }
            let (lo, hi) = (bounds[a].0.max(bounds[b].0), bounds[a].1.min(bounds[b].1));
            if lo.y > hi.y || lo.z > hi.z {
                continue;
            }
            let (ra, rb) = (find(&mut root, a), find(&mut root, b));
            if ra != rb && boxes[a].overlaps(&boxes[b]) {
                root[ra.max(rb)] = ra.min(rb);
            }
        }
    }
    // Every root is its group's smallest index, so groups come out in scene order.
    let mut slot = vec![usize::MAX; members.len()];
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for i in 0..members.len() {
        let r = find(&mut root, i);
        if slot[r] == usize::MAX {
            slot[r] = groups.len();
            groups.push(Vec::new());
        }
        groups[slot[r]].push(i);
    }
    groups
}

/// Up to six names, then how many more: for messages about many volumes.
fn name_list(names: &[String]) -> String {
    match names.len() {
        0..=6 => names.join(", "),
        n => format!("{}, … and {} more ({n} volumes)", names[..5].join(", "), n - 5),
    }
}

/// A phase lobe weight: one value, or a grid file on the medium's lattice.
enum Weight {
    Const(f32),
    Grid(String),
}

/// An exported medium and the box holding it.
struct Medium {
    /// Name of the volume(s), for the XML comment.
    label: String,
    sigma_t: String,
    /// `[0,1]³` of every gridvolume of this medium → world.
    grid_to_world: Mat4,
    /// `[−1,1]³` of the boundary cube → world.
    shape_to_world: Mat4,
    scale: f32,
    albedo: Weight3,
    /// Lobes with the chain of `blendphase` weights (one fewer than lobes).
    lobes: Vec<Lobe>,
    chain: Vec<Weight>,
}

/// An albedo: one RGB value or a three-channel grid file.
enum Weight3 {
    Const(Vec3),
    Grid(String),
}

struct Builder<'a> {
    stem: &'a str,
    grids: Vec<(String, VolGrid)>,
    warnings: Vec<String>,
    bakes: Vec<Bake>,
    media: Vec<Medium>,
}

/// Mitsuba's `blendphase` chain for lobe weights `w` (summing to 1 per cell; one value per cell
/// of `cells`, or a single value): level j blends lobe j (weight 0) against the rest (weight 1),
/// so its weight is `1 − wj / (1 − Σi<j wi)`.
fn chain_weights(w: &[Vec<f32>]) -> Vec<Vec<f32>> {
    let n = w.first().map_or(0, Vec::len);
    let mut rest = vec![1.0f32; n];
    let mut out = Vec::new();
    for lobe in &w[..w.len().saturating_sub(1)] {
        let level: Vec<f32> = lobe
            .iter()
            .zip(&mut rest)
            .map(|(&wj, r)| {
                let a = if *r > 1e-6 { (1.0 - wj / *r).clamp(0.0, 1.0) } else { 0.0 };
                *r -= wj;
                a
            })
            .collect();
        out.push(level);
    }
    out
}

impl Builder<'_> {
    fn warn(&mut self, w: String) {
        self.warnings.push(w);
    }

    fn scene_warnings(&mut self, scene: &Scene) {
        if scene.ambient != Vec3::ZERO {
            self.warn(format!(
                "ambient {} dropped: Mitsuba has no unshadowed ambient term (an environment emitter would be \
                 shadowed and scattered, a different model)",
                scene.ambient
            ));
        }
        if scene.background != Vec3::ZERO {
            self.warn(format!(
                "background {} not exported: kasumi composites it only into PNG output, while in Mitsuba an \
                 environment would also light the media; Mitsuba's image has a black background",
                scene.background
            ));
        }
    }

    /// One warning per material and thing it does that Mitsuba cannot express, naming the
    /// volumes that use it.
    fn material_warnings(&mut self, scene: &Scene) {
        for (k, m) in scene.materials.iter().enumerate() {
            let names: Vec<String> = scene.volumes.iter().filter(|v| v.material == k).map(|v| v.name.clone()).collect();
            if names.is_empty() {
                continue;
            }
            let who = format!("material {:?} (volumes {})", m.name, name_list(&names));
            if m.attenuation.is_some() {
                self.warn(format!(
                    "{who}: attenuation curve dropped: Mitsuba's shadows use σt itself, not a remapped density"
                ));
            }
            let what = match m.kind {
                MaterialKind::Phase { .. } if m.emission != Vec3::ZERO => {
                    format!("emission {} dropped: Mitsuba 3.9.1's heterogeneous medium does not emit", m.emission)
                }
                MaterialKind::Phase { .. } => continue,
                MaterialKind::Phong { .. } => "Phong voxel shading (Kd, Ks, shininess) cannot be expressed by a \
                     Mitsuba medium: exported as absorbing only (albedo 0), so it still shadows and hides what is \
                     behind it"
                    .into(),
                MaterialKind::AbsorbingEmissive | MaterialKind::Temperature { .. } => {
                    "emission dropped (Mitsuba 3.9.1's heterogeneous medium does not emit): exported as absorbing \
                     only (albedo 0)"
                        .into()
                }
                MaterialKind::Emissive => "emissive, non-absorbing volumes left out: Mitsuba 3.9.1's heterogeneous \
                     medium does not emit, and these neither absorb nor scatter"
                    .into(),
            };
            self.warn(format!("{who}: {what}"));
        }
    }

    /// What volume `i` contributes; `None` for non-absorbing emissive volumes, which have
    /// nothing Mitsuba can show ([`Self::material_warnings`] says so).
    fn member(scene: &Scene, i: usize, v: &Volume) -> Option<Member> {
        let m: &Material = scene.material_of(v);
        let (albedo, lobes) = match &m.kind {
            MaterialKind::Phase { albedo, phase } => (*albedo, lobes(phase)),
            MaterialKind::Phong { .. } | MaterialKind::AbsorbingEmissive | MaterialKind::Temperature { .. } => {
                (Vec3::ZERO, vec![(Lobe::Isotropic, 1.0)])
            }
            MaterialKind::Emissive => return None,
        };
        Some(Member {
            index: i,
            sigma_per_value: m.gamma * v.density_scale,
            albedo,
            lobes,
            transform: v.transform,
            dims: scene.grid_of(v).dims(),
        })
    }

    fn file(&self, what: &str) -> String {
        format!("{}_{what}.vol", self.stem)
    }

    /// A volume that overlaps nothing: its padded grid (shared between instances of one grid).
    fn single(&mut self, scene: &Scene, m: &Member) {
        let v = &scene.volumes[m.index];
        let name = self.file(&format!("grid{}", v.grid));
        if !self.grids.iter().any(|(n, _)| *n == name) {
            let g = scene.grid_of(v);
            let (n, p) = (g.dims(), g.dims() + 2);
            let mut data = vec![0.0f32; p.x as usize * p.y as usize * p.z as usize];
            for z in 0..n.z {
                for y in 0..n.y {
                    let src = ((z * n.y + y) * n.x) as usize;
                    let dst = (((z + 1) * p.y + y + 1) * p.x + 1) as usize;
                    data[dst..dst + n.x as usize].copy_from_slice(&g.density()[src..src + n.x as usize]);
                }
            }
            let h = 1.0 / n.as_vec3();
            self.grids.push((name.clone(), VolGrid { dims: p, channels: 1, bbox: (-h, 1.0 + h), data }));
        }
        let h = 1.0 / m.dims.as_vec3();
        let t = &m.transform;
        let placed = Mat4::from_scale_rotation_translation(t.scale, t.rotation, t.translation);
        let (grid_to_world, support) = (placed * unit_box(-h, 1.0 + h), placed * unit_box(-0.5 * h, 1.0 + 0.5 * h));
        let (lobes, w): (Vec<Lobe>, Vec<Vec<f32>>) = m.lobes.iter().map(|&(l, w)| (l, vec![w])).unzip();
        let chain = chain_weights(&w).into_iter().map(|c| Weight::Const(c[0])).collect();
        self.media.push(Medium {
            label: format!("volume {:?}", v.name),
            sigma_t: name,
            grid_to_world,
            shape_to_world: support * cube_to_unit(),
            scale: m.sigma_per_value,
            albedo: Weight3::Const(m.albedo),
            lobes,
            chain,
        });
    }

    /// Bakes overlapping volumes into one grid (see the module docs).
    fn bake(&mut self, scene: &Scene, group: &[&Member], options: &ExportOptions) -> Result<(), MitsubaError> {
        let names: Vec<String> = group.iter().map(|m| scene.volumes[m.index].name.clone()).collect();
        let lat = Lattice::for_group(group);
        let cells = lat.dims.x as u64 * lat.dims.y as u64 * lat.dims.z as u64;
        if cells > options.max_baked_cells {
            return Err(MitsubaError::Refused(format!(
                "volumes {} overlap and must be baked into one grid, which at the finest cell size of the group \
                 needs {}×{}×{} = {cells} cells, more than the limit of {}; raise the limit (`kasumi export --max-baked-cells`), \
                 or move the volumes apart",
                name_list(&names),
                lat.dims.x,
                lat.dims.y,
                lat.dims.z,
                options.max_baked_cells
            )));
        }
        let mut all_lobes: Vec<Lobe> = Vec::new();
        for m in group {
            for &(l, _) in &m.lobes {
                if !all_lobes.contains(&l) {
                    all_lobes.push(l);
                }
            }
        }
        let n = cells as usize;
        let mut sigma_t = vec![0.0f32; n];
        let mut sigma_s = vec![Vec3::ZERO; n];
        let mut lobe_mass = vec![vec![0.0f32; n]; all_lobes.len()];
        for m in group {
            let grid = scene.grid_of(&scene.volumes[m.index]);
            lat.for_cells_in(m, |i, x| {
                let st = m.sigma_per_value * grid.sample_density(m.transform.to_local(x));
                sigma_t[i] += st;
                let ss = st * m.albedo;
                sigma_s[i] += ss;
                let mean = ss.element_sum() / 3.0;
                for &(l, w) in &m.lobes {
                    let j = all_lobes.iter().position(|&a| a == l).unwrap_or_default();
                    lobe_mass[j][i] += mean * w;
                }
            });
        }
        // Cells outside every volume still take part in Mitsuba's trilinear interpolation of
        // albedo and phase weights: give them their neighbourhood's σt-weighted values so a
        // boundary does not blend towards an arbitrary albedo.
        let scatterers: Vec<&&Member> = group.iter().filter(|m| m.albedo != Vec3::ZERO).collect();
        let uniform_albedo = group.iter().all(|m| m.albedo == group[0].albedo);
        let uniform_phase = scatterers.iter().all(|m| m.lobes == scatterers[0].lobes);
        let albedo_cells: Vec<Vec3> =
            if uniform_albedo { vec![group[0].albedo; n] } else { lat.fill(&sigma_t, |i| sigma_s[i], Vec3::ZERO) };
        let label = format!("volumes {} (baked)", name_list(&names));
        let albedo = if uniform_albedo {
            Weight3::Const(group[0].albedo)
        } else {
            let data = albedo_cells.iter().flat_map(|a| a.to_array()).collect();
            let name = self.file(&format!("bake{}_albedo", self.bakes.len()));
            self.grids.push((name.clone(), lat.vol(3, data)));
            Weight3::Grid(name)
        };
        let (lobes, chain) = match scatterers.first() {
            Some(first) if uniform_phase => {
                let (lobes, w): (Vec<Lobe>, Vec<Vec<f32>>) = first.lobes.iter().map(|&(l, w)| (l, vec![w])).unzip();
                (lobes, chain_weights(&w).into_iter().map(|c| Weight::Const(c[0])).collect())
            }
            Some(_) => {
                let mass: f32 = lobe_mass.iter().flatten().sum();
                let total: Vec<f32> = (0..n).map(|i| lobe_mass.iter().map(|l| l[i]).sum()).collect();
                let w: Vec<Vec<f32>> = (0..all_lobes.len())
                    .map(|j| lat.fill(&total, |i| lobe_mass[j][i], lobe_mass[j].iter().sum::<f32>() / mass.max(1e-30)))
                    .collect();
                let mut chain = Vec::new();
                for (k, level) in chain_weights(&w).into_iter().enumerate() {
                    let name = self.file(&format!("bake{}_phase{k}", self.bakes.len()));
                    self.grids.push((name.clone(), lat.vol(1, level)));
                    chain.push(Weight::Grid(name));
                }
                (all_lobes, chain)
            }
            None => (vec![Lobe::Isotropic], Vec::new()),
        };
        let (e_t, e_s) = lat.error(scene, group, &sigma_t, &albedo_cells);
        let sigma_t_name = self.file(&format!("bake{}_sigma_t", self.bakes.len()));
        self.grids.push((sigma_t_name.clone(), lat.vol(1, sigma_t)));
        let bake =
            Bake { volumes: names, dims: lat.dims, lattice_exact: lat.exact, sigma_t_rel_l2: e_t, sigma_s_rel_l2: e_s };
        self.warn(format!("{bake}"));
        self.bakes.push(bake);
        self.media.push(Medium {
            label,
            sigma_t: sigma_t_name,
            grid_to_world: lat.to_world,
            shape_to_world: lat.to_world * cube_to_unit(),
            scale: 1.0,
            albedo,
            lobes,
            chain,
        });
        Ok(())
    }

    fn xml(&self, scene: &Scene, options: &ExportOptions) -> String {
        let mut s = String::new();
        let _ = writeln!(s, r#"<?xml version="1.0" encoding="utf-8"?>"#);
        let _ = writeln!(s, "<!-- Exported by kasumi {}. -->", env!("CARGO_PKG_VERSION"));
        for w in &self.warnings {
            let _ = writeln!(s, "<!-- warning: {} -->", w.replace("--", "- -"));
        }
        let _ = writeln!(s, r#"<scene version="3.0.0">"#);
        let _ = writeln!(
            s,
            r#"  <integrator type="volpath"><integer name="max_depth" value="{}"/></integrator>"#,
            options.max_depth
        );
        for (k, m) in self.media.iter().enumerate() {
            self.medium_xml(&mut s, k, m);
        }
        self.sensor_xml(&mut s, scene, options);
        for l in &scene.lights {
            let _ = match *l {
                Light::Directional { direction: d, irradiance: e } => writeln!(
                    s,
                    r#"  <emitter type="directional"><vector name="direction" value="{}, {}, {}"/><rgb name="irradiance" value="{}, {}, {}"/></emitter>"#,
                    d.x, d.y, d.z, e.x, e.y, e.z
                ),
                Light::Point { position: p, intensity: i } => writeln!(
                    s,
                    r#"  <emitter type="point"><point name="position" value="{}, {}, {}"/><rgb name="intensity" value="{}, {}, {}"/></emitter>"#,
                    p.x, p.y, p.z, i.x, i.y, i.z
                ),
            };
        }
        for (k, m) in self.media.iter().enumerate() {
            let _ = writeln!(
                s,
                "  <shape type=\"cube\">\n    {}\n    <bsdf type=\"null\"/>\n    <ref name=\"interior\" id=\"medium{k}\"/>\n  </shape>",
                matrix_xml("to_world", m.shape_to_world)
            );
        }
        s.push_str("</scene>\n");
        s
    }

    fn medium_xml(&self, s: &mut String, k: usize, m: &Medium) {
        let grid = |name: &str, file: &str| {
            format!(
                "<volume type=\"gridvolume\" name=\"{name}\"><string name=\"filename\" value=\"{file}\"/>{}</volume>",
                matrix_xml("to_world", m.grid_to_world)
            )
        };
        let _ = writeln!(s, "  <!-- {} -->", m.label.replace("--", "- -"));
        let _ = writeln!(s, "  <medium type=\"heterogeneous\" id=\"medium{k}\">");
        let _ = writeln!(s, "    {}", grid("sigma_t", &m.sigma_t));
        let _ = writeln!(s, "    <float name=\"scale\" value=\"{}\"/>", m.scale);
        let _ = match &m.albedo {
            Weight3::Const(a) => writeln!(s, "    <rgb name=\"albedo\" value=\"{}, {}, {}\"/>", a.x, a.y, a.z),
            Weight3::Grid(f) => writeln!(s, "    {}", grid("albedo", f)),
        };
        let weight = |w: &Weight| match w {
            Weight::Const(w) => format!(r#"<float name="weight" value="{w}"/>"#),
            Weight::Grid(f) => grid("weight", f),
        };
        let phase = phase_xml(&m.lobes, &m.chain, None, &weight);
        let _ = writeln!(s, "    {phase}\n  </medium>");
    }

    fn sensor_xml(&self, s: &mut String, scene: &Scene, options: &ExportOptions) {
        let c = &scene.camera;
        let lookat = format!(
            r#"<lookat origin="{}, {}, {}" target="{}, {}, {}" up="{}, {}, {}"/>"#,
            c.position.x, c.position.y, c.position.z, c.target.x, c.target.y, c.target.z, c.up.x, c.up.y, c.up.z
        );
        let (w, h) = (scene.film.width, scene.film.height);
        let _ = match c.projection {
            Projection::Perspective { fov_y_deg } => writeln!(
                s,
                "  <sensor type=\"perspective\">\n    <float name=\"fov\" value=\"{fov_y_deg}\"/>\n    <string name=\"fov_axis\" value=\"y\"/>\n    <float name=\"near_clip\" value=\"0.0001\"/>\n    <transform name=\"to_world\">{lookat}</transform>"
            ),
            Projection::Orthographic { height } => {
                let half_width = 0.5 * height * w as f32 / h as f32;
                writeln!(
                    s,
                    "  <sensor type=\"orthographic\">\n    <float name=\"near_clip\" value=\"0.0001\"/>\n    <transform name=\"to_world\"><scale x=\"{half_width}\" y=\"{half_width}\"/>{lookat}</transform>"
                )
            }
        };
        // A camera inside a medium must be told so, or its rays start in vacuum.
        let inside = self.media.iter().position(|m| {
            let l = m.shape_to_world.inverse().transform_point3(c.position);
            l.abs().max_element() < 1.0
        });
        if let Some(k) = inside {
            let _ = writeln!(s, "    <ref name=\"medium\" id=\"medium{k}\"/>");
        }
        let _ = writeln!(
            s,
            "    <sampler type=\"independent\"><integer name=\"sample_count\" value=\"{}\"/></sampler>\n    <film type=\"hdrfilm\"><integer name=\"width\" value=\"{w}\"/><integer name=\"height\" value=\"{h}\"/><string name=\"pixel_format\" value=\"rgb\"/><rfilter type=\"box\"/></film>\n  </sensor>",
            options.spp
        );
    }
}

/// Maps `[0,1]³` onto the box `[lo, hi]` (per axis).
fn unit_box(lo: Vec3, hi: Vec3) -> Mat4 {
    Mat4::from_translation(lo) * Mat4::from_scale(hi - lo)
}

/// Maps Mitsuba's cube `[−1,1]³` onto `[0,1]³`.
fn cube_to_unit() -> Mat4 {
    Mat4::from_translation(Vec3::splat(0.5)) * Mat4::from_scale(Vec3::splat(0.5))
}

/// The `blendphase` chain: level j blends lobe j (`weight` 0, named first) against the rest.
fn phase_xml(lobes: &[Lobe], chain: &[Weight], name: Option<&str>, weight: &dyn Fn(&Weight) -> String) -> String {
    let attr = name.map_or(String::new(), |n| format!(r#" name="{n}""#));
    match (lobes, chain) {
        ([first, rest @ ..], [w, chain @ ..]) if !rest.is_empty() => format!(
            r#"<phase type="blendphase"{attr}>{}{}{}</phase>"#,
            weight(w),
            first.xml(r#" name="phase_0""#),
            phase_xml(rest, chain, Some("phase_1"), weight)
        ),
        _ => lobes[0].xml(&attr),
    }
}

fn matrix_xml(name: &str, m: Mat4) -> String {
    let rows: Vec<String> = (0..4).flat_map(|r| (0..4).map(move |c| m.col(c)[r].to_string())).collect();
    format!(r#"<transform name="{name}"><matrix value="{}"/></transform>"#, rows.join(" "))
}

/// The baked grid's lattice: cells of size `cell` in the frame of `rotation`, corner at `origin`.
struct Lattice {
    dims: UVec3,
    /// True when every member's cells coincide with the lattice's.
    exact: bool,
    /// `[0,1]³` of the lattice's box → world.
    to_world: Mat4,
}

impl Lattice {
    fn for_group(group: &[&Member]) -> Self {
        let r = group[0].transform.rotation;
        let same_rotation = group.iter().all(|m| m.transform.rotation.dot(r).abs() > 1.0 - 1e-6);
        let cell_of = |m: &Member| m.transform.cell_size(m.dims);
        let cell = if same_rotation {
            group.iter().fold(Vec3::INFINITY, |c, m| c.min(cell_of(m)))
        } else {
            Vec3::splat(group.iter().fold(f32::INFINITY, |c, m| c.min(cell_of(m).min_element())))
        };
        let frame = |p: Vec3| r.inverse() * (p - group[0].transform.translation);
        let (mut lo, mut hi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
        for m in group {
            let pad = 0.5 / m.dims.as_vec3();
            for c in Aabb::new(-pad, Vec3::ONE + pad).corners() {
                let p = frame(m.transform.to_world(c));
                (lo, hi) = (lo.min(p), hi.max(p));
            }
        }
        // One whole zero cell beyond the support on every side, as for a single volume.
        let first = (lo / cell - 1e-4).floor() - 1.0;
        let last = (hi / cell + 1e-4).ceil() + 1.0;
        let dims = (last - first).as_uvec3();
        let origin = first * cell;
        let on_lattice = |x: f32| (x - x.round()).abs() < 1e-3;
        let exact = same_rotation
            && group.iter().all(|m| {
                let k = frame(m.transform.translation) / cell;
                ((cell_of(m) - cell).abs() / cell).max_element() < 1e-4
                    && on_lattice(k.x)
                    && on_lattice(k.y)
                    && on_lattice(k.z)
            });
        let to_world = Mat4::from_rotation_translation(r, group[0].transform.translation)
            * unit_box(origin, origin + cell * dims.as_vec3());
        Self { dims, exact, to_world }
    }

    fn world(&self, c: Vec3) -> Vec3 {
        self.to_world.transform_point3(c / self.dims.as_vec3())
    }

    /// Calls `f(index, world centre)` for every lattice cell whose centre can lie in `m`'s
    /// support.
    fn for_cells_in(&self, m: &Member, mut f: impl FnMut(usize, Vec3)) {
        let local = self.to_world.inverse();
        let (mut lo, mut hi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
        let pad = 0.5 / m.dims.as_vec3();
        for c in Aabb::new(-pad, Vec3::ONE + pad).corners() {
            let p = local.transform_point3(m.transform.to_world(c)) * self.dims.as_vec3();
            (lo, hi) = (lo.min(p), hi.max(p));
        }
        let lo = (lo - 0.5).floor().max(Vec3::ZERO).as_uvec3();
        let hi = (hi + 0.5).ceil().as_uvec3().min(self.dims);
        for z in lo.z..hi.z {
            for y in lo.y..hi.y {
                for x in lo.x..hi.x {
                    let i = ((z * self.dims.y + y) * self.dims.x + x) as usize;
                    f(i, self.world(UVec3::new(x, y, z).as_vec3() + 0.5));
                }
            }
        }
    }

    /// `value(i) / weight[i]` per cell; where `weight` is zero, the ratio of the sums over the
    /// 3×3×3 neighbourhood, and `default` where that is empty too.
    fn fill<T>(&self, weight: &[f32], value: impl Fn(usize) -> T, default: T) -> Vec<T>
    where
        T: Copy + Default + core::ops::Add<Output = T> + core::ops::Mul<f32, Output = T>,
    {
        let d = self.dims.as_ivec3();
        (0..weight.len())
            .map(|i| {
                if weight[i] > 0.0 {
                    return value(i) * (1.0 / weight[i]);
                }
                let c = IVec3::new(i as i32 % d.x, (i as i32 / d.x) % d.y, i as i32 / (d.x * d.y));
                let (mut v, mut w) = (T::default(), 0.0f32);
                for dz in -1..=1 {
                    for dy in -1..=1 {
                        for dx in -1..=1 {
                            let q = c + IVec3::new(dx, dy, dz);
                            if q.cmpge(IVec3::ZERO).all() && q.cmplt(d).all() {
                                let j = ((q.z * d.y + q.y) * d.x + q.x) as usize;
                                v = v + value(j);
                                w += weight[j];
                            }
                        }
                    }
                }
                if w > 0.0 { v * (1.0 / w) } else { default }
            })
            .collect()
    }

    fn vol(&self, channels: u32, data: Vec<f32>) -> VolGrid {
        let bbox = (self.world(Vec3::ZERO), self.world(self.dims.as_vec3()));
        VolGrid { dims: self.dims, channels, bbox: (bbox.0.min(bbox.1), bbox.0.max(bbox.1)), data }
    }

    /// relL2 of σt and σs as Mitsuba interpolates them, against the exact sums over `group`,
    /// at the lattice's interior cell corners.
    fn error(&self, scene: &Scene, group: &[&Member], sigma_t: &[f32], albedo: &[Vec3]) -> (f64, f64) {
        let (mut dt, mut nt, mut ds, mut ns) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let d = self.dims;
        for z in 1..d.z {
            for y in 1..d.y {
                for x in 1..d.x {
                    let u = UVec3::new(x, y, z).as_vec3() / d.as_vec3();
                    let p = self.to_world.transform_point3(u);
                    let (mut et, mut es) = (0.0f32, Vec3::ZERO);
                    for m in group {
                        let grid = scene.grid_of(&scene.volumes[m.index]);
                        let st = m.sigma_per_value * grid.sample_density(m.transform.to_local(p));
                        et += st;
                        es += st * m.albedo;
                    }
                    let bt = trilinear(d, u, |i| sigma_t[i]);
                    let bs = bt * trilinear(d, u, |i| albedo[i]);
                    dt += f64::from(bt - et).powi(2);
                    nt += f64::from(et).powi(2);
                    ds += f64::from((bs - es).length_squared());
                    ns += f64::from(es.length_squared());
                }
            }
        }
        let rel = |d: f64, n: f64| if n > 0.0 { (d / n).sqrt() } else { 0.0 };
        (rel(dt, nt), rel(ds, ns))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_removes_the_grids_it_wrote() {
        let dir = tempfile::tempdir().unwrap();
        let grid = VolGrid { dims: UVec3::ONE, channels: 1, bbox: (Vec3::ZERO, Vec3::ONE), data: vec![1.0] };
        let export = Export {
            xml: "<scene/>".into(),
            grids: vec![("out_a.vol".into(), grid.clone()), ("out_b.vol".into(), grid)],
            warnings: Vec::new(),
            bakes: Vec::new(),
        };
        // A folder where the XML goes: the grids are written, then the XML fails.
        let xml = dir.path().join("out.xml");
        std::fs::create_dir(&xml).unwrap();
        let e = export.write(&xml).unwrap_err();
        assert!(e.to_string().contains("out.xml"), "{e}");
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left, ["out.xml"], "only the folder that was there before is left");
    }
}

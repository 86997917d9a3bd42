//! Instance merging: many small overlapping instances of one material resampled into one
//! coarse grid, a level of detail *across* instances.
//!
//! ## Why
//!
//! Level of detail per instance ([`crate::lod`]) stops at one cell per instance, and a cell's
//! kernel reaches a cell beyond it on every side: a cumulus of 75,290 particles that overlap six
//! deep still draws 75,290 splats, each three particle widths across, six or more over every
//! pixel. What the image needs at that distance is the *sum* of the particles' densities on a
//! grid whose cells are about a pixel: one layer of splats per cell of depth, no overdraw from
//! the overlap. So every group of instances that share an absorbing material (and carry no
//! per-voxel normals, which a sum does not keep) becomes one axis-aligned grid over the group's
//! bounds, with [`MergeSettings::cells`] cells along its longest axis. Pure emitters are never
//! merged: they are thin (a lightning channel).
//!
//! ## What it keeps
//!
//! **Mass.** Each source cell (of the instance's mip level whose cells are at most one merged
//! cell, [`crate::lod::MipChain`]) carries the mass `density_scale · ρ · V_cell`, deposited
//! trilinearly (cloud-in-cell) at its centre onto the merged cells' centres; the merged density
//! is mass over merged cell volume. The total mass, hence the optical depth integrated over any
//! family of parallel rays, is kept exactly (`merging_keeps_the_mass`). The merged grid has a
//! cell of padding on every side, so nothing is clipped.
//!
//! **Emitted power.** Where the sources emit per cell (a temperature or emission channel: the
//! explosion's particles), each also deposits `mass · Ie` (its cell's emission factor,
//! [`crate::shading::cell_emission`], the temperature map applied at the source), and the
//! merged grid carries the emission channel `Σ mass·Ie / Σ mass`: the power `γ·ρ·Ie` it emits
//! is the sum of the sources'. Averaging the temperature instead would let thick cool soot
//! dim the thin hot flame that overlaps it, since the map is far from linear (Stefan–Boltzmann
//! above ignition). A merged [`MaterialKind::Temperature`] group is drawn with the same
//! material as [`MaterialKind::AbsorbingEmissive`], whose `J = Ie` it already was
//! ([`derived_materials`], appended to the merged scene's materials).
//!
//! **What it loses** is detail below the merged cell: each particle's own soft edge and noise,
//! and, in sparse media, the clumping that makes a clump more transparent than its mass spread
//! out (`exp(−τ)` averages above `exp(−mean τ)`): merged clumps come out too opaque, and too
//! blurred where they are drawn larger than they are. So the merge measures, per group, the
//! *clumping* of the sources on the merged cells ([`MergeStats::clumping`]: 0 for a continuous
//! medium, towards 1 for isolated clumps) and, with [`MergeSettings::max_clumping`], leaves
//! clumped groups as instances. [`auto_merge`] (the default of `kasumi render`) picks cells of
//! about a pixel for the view and sets that limit; the viewer merges scenes of many voxels at a
//! fixed size. Its error is measured against the reference like any other level of detail
//! (docs/lod.md §5).
//!
//! Sources: Ota et al. 2002 (the seed paper: clouds from many small 3D textures, whose level of
//! detail they note is easy); the cloud-in-cell deposit of particle-mesh methods (Hockney &
//! Eastwood, "Computer Simulation Using Particles", 1981), mass-preserving by construction.

use std::sync::Arc;

use glam::{UVec3, Vec3};
use rayon::prelude::*;

use crate::lod::MipChain;
use crate::scene::volume::cell_centre;
use crate::scene::{Aabb, Grid, Material, MaterialKind, Scene, Transform, Volume};
use crate::shading::cell_emission;
use crate::{ModelError, lod};

/// How instances are merged.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MergeSettings {
    /// Cells of each merged grid along the longest axis of its group's bounds (2..=1024).
    pub cells: u32,
    /// Groups of fewer instances stay as they are.
    pub min_instances: usize,
    /// Groups whose clumping ([`MergeStats::clumping`]) exceeds this stay as they are; `None`
    /// merges every group.
    #[serde(default)]
    pub max_clumping: Option<f32>,
}

impl MergeSettings {
    /// `cells` cells along the longest axis, groups of at least 16 instances, however clumped.
    #[must_use]
    pub fn with_cells(cells: u32) -> Self {
        Self { cells, min_instances: 16, max_clumping: None }
    }
}

/// The clumping above which the automatic merge ([`auto_merge`]) leaves a group alone. The
/// particle clouds measure 0.0005–0.04 at 64–400 cells, the 1,500 sparse spheres that merging
/// makes 17–40 points worse 0.28–0.64 at 16–128 cells (kasumi-scenes'
/// `sparse_clumps_are_detected_and_left_unmerged`, docs/lod.md §5).
pub const AUTO_MAX_CLUMPING: f32 = 0.1;

/// What [`merge_instances`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct MergeStats {
    /// Merged grids made.
    pub groups: usize,
    /// Instances they replace.
    pub instances: usize,
    /// Non-empty cells of the merged grids.
    pub cells: usize,
    /// The largest clumping over the groups looked at, merged or not: the mass-weighted relative
    /// variance of the source density within the merged cells, 0 for media continuous on the
    /// merged cell's scale, towards 1 for isolated clumps much smaller than a cell.
    pub clumping: f32,
    /// Groups left as instances because their clumping exceeded `max_clumping`.
    pub refused: usize,
}

/// `scene` with every group of at least `settings.min_instances` instances of one material
/// (their grids holding no normals) replaced by one merged grid, unless its clumping exceeds
/// `settings.max_clumping`; the other instances are kept, in order, then each group left
/// unmerged, then the merged grids.
pub fn merge_instances(scene: &Scene, settings: &MergeSettings) -> Result<(Scene, MergeStats), ModelError> {
    if !(2..=1024).contains(&settings.cells) {
        return Err(ModelError::new(
            "merge.cells".to_owned(),
            format!("{} cells: use 2 to 1024 cells along the longest axis", settings.cells),
        ));
    }
    let groups = groups(scene, settings.min_instances);
    let mut merged = vec![false; scene.volumes.len()];
    for &i in groups.iter().flatten() {
        merged[i] = true;
    }
    let mut out = Scene {
        grids: Vec::new(),
        materials: scene.materials.iter().cloned().chain(derived_materials(&scene.materials)).collect(),
        volumes: Vec::new(),
        lights: scene.lights.clone(),
        ambient: scene.ambient,
        background: scene.background,
        camera: scene.camera,
        film: scene.film,
    };
    // Kept instances keep their grids (renumbered); merged grids follow.
    let mut grid_slot = vec![None; scene.grids.len()];
    for (v, _) in scene.volumes.iter().zip(&merged).filter(|(_, m)| !**m) {
        keep(scene, v, &mut out, &mut grid_slot);
    }
    let mut chains: Vec<Option<MipChain>> = vec![None; scene.grids.len()];
    let mut stats = MergeStats::default();
    for group in &groups {
        for &i in group {
            let g = scene.volumes[i].grid;
            if chains[g].is_none() {
                chains[g] = Some(MipChain::build(scene.grids[g].clone(), MERGE_LEVELS).map_err(|e| {
                    ModelError::new(format!("grids[{g}] (mip level for merging) {}", e.path), e.reason)
                })?);
            }
        }
        let material = scene.volumes[group[0]].material;
        let emits = emits(scene, group);
        let source_material = emits.then(|| &scene.materials[material]);
        let merged = merge_group(scene, group, &chains, settings.cells, source_material)?;
        stats.clumping = stats.clumping.max(merged.clumping);
        if settings.max_clumping.is_some_and(|limit| merged.clumping > limit) {
            stats.refused += 1;
            for &i in group {
                keep(scene, &scene.volumes[i], &mut out, &mut grid_slot);
            }
            continue;
        }
        out.grids.push(merged.grid);
        // The emission channel holds the temperature map's colours.
        let material = derived_material_index(&scene.materials, material).unwrap_or(material);
        out.volumes.push(Volume {
            name: format!(
                "merged {} ({} instances)",
                scene.materials[scene.volumes[group[0]].material].name,
                group.len()
            ),
            grid: out.grids.len() - 1,
            material,
            transform: merged.transform,
            density_scale: 1.0,
        });
        stats.groups += 1;
        stats.instances += group.len();
        stats.cells += merged.non_empty;
    }
    Ok((out, stats))
}

/// Appends instance `v` of `scene` to `out` unmerged, its grid copied once (`grid_slot` maps
/// `scene`'s grids to `out`'s).
fn keep(scene: &Scene, v: &Volume, out: &mut Scene, grid_slot: &mut [Option<usize>]) {
    let slot = *grid_slot[v.grid].get_or_insert_with(|| {
        out.grids.push(scene.grids[v.grid].clone());
        out.grids.len() - 1
    });
    out.volumes.push(Volume { grid: slot, ..v.clone() });
}

/// The groups of at least `min_instances` (and 2) mergeable instances, one per material. Pure
/// emitters (a lightning bolt's segments) are thin: a sum over coarse cells would spread the
/// channel, so they keep their own grids and levels; so do grids with normals, which a sum
/// does not keep.
fn groups(scene: &Scene, min_instances: usize) -> Vec<Vec<usize>> {
    let mergeable = |v: &Volume| scene.material_of(v).absorbs() && scene.grid_of(v).normals().is_none();
    let mut groups: Vec<Vec<usize>> = vec![Vec::new(); scene.materials.len()];
    for (i, v) in scene.volumes.iter().enumerate() {
        if mergeable(v) {
            groups[v.material].push(i);
        }
    }
    groups.retain(|g| g.len() >= min_instances.max(2));
    groups
}

/// The materials a merged scene appends to its source's: for each [`MaterialKind::Temperature`]
/// material, in order, the same material as [`MaterialKind::AbsorbingEmissive`], which draws the
/// merged grids whose emission channel holds its map's colours. Derived from `materials`
/// alone, so that edits to the source's materials can be carried over.
#[must_use]
pub fn derived_materials(materials: &[Material]) -> Vec<Material> {
    materials
        .iter()
        .filter(|m| matches!(m.kind, MaterialKind::Temperature { .. }))
        .map(|m| Material { name: format!("{} (merged)", m.name), kind: MaterialKind::AbsorbingEmissive, ..m.clone() })
        .collect()
}

/// Where [`derived_materials`] puts material `k`'s derived material in a merged scene; `None`
/// for a material that is not a temperature map.
fn derived_material_index(materials: &[Material], k: usize) -> Option<usize> {
    let is_map = |m: &Material| matches!(m.kind, MaterialKind::Temperature { .. });
    is_map(&materials[k]).then(|| materials.len() + materials[..k].iter().filter(|m| is_map(m)).count())
}

/// True when the instances `group` emit per cell (a temperature material, or an emission
/// channel), so that their merged grid carries an emission channel.
fn emits(scene: &Scene, group: &[usize]) -> bool {
    group.iter().any(|&i| {
        let v = &scene.volumes[i];
        matches!(scene.material_of(v).kind, MaterialKind::Temperature { .. }) || scene.grid_of(v).emission().is_some()
    })
}

/// The most cells along a group's longest axis that [`auto_merge`] picks: a 512-cell grid over
/// the paper's cloud is 512 × 300 × 300 cells, 0.2 GB of density.
pub const AUTO_MAX_CELLS: u32 = 512;

/// The merge a one-shot render of `scene` at `size` pixels should use, or `None` when merging
/// would not draw less. For the group of the most instances (groups of at least 16 instances,
/// as [`MergeSettings::with_cells`]), the merged cells are about one pixel where the group is
/// nearest the camera (the finest the view resolves), no finer than the instances' own cells
/// and at most [`AUTO_MAX_CELLS`] along its longest axis. It merges only if the merged grid has
/// fewer than half the group's level-0 cells, and leaves groups clumped above
/// [`AUTO_MAX_CLUMPING`] alone (decided when merging, [`MergeStats::refused`]).
#[must_use]
pub fn auto_merge(scene: &Scene, size: [u32; 2]) -> Option<MergeSettings> {
    let min_instances = 16;
    let group = groups(scene, min_instances).into_iter().max_by_key(Vec::len)?;
    let bounds = group.iter().fold(Aabb::EMPTY, |b, &i| b.union(scene.volume_bounds(i)));
    let extent = (bounds.max - bounds.min).max_element();
    let finest = group
        .iter()
        .map(|&i| {
            let v = &scene.volumes[i];
            v.transform.cell_size(scene.grid_of(v).dims()).min_element()
        })
        .fold(f32::INFINITY, f32::min);
    let view = scene.camera.view(size[0], size[1]);
    // The world size of a pixel at the group's nearest depth (the eye inside or behind the
    // bounds: as fine as the instances' cells).
    let pixel = if view.orthographic {
        2.0 * view.half_extent / view.height as f32
    } else {
        let near =
            bounds.corners().map(|c| (c - view.position).dot(view.forward)).into_iter().fold(f32::INFINITY, f32::min);
        2.0 * view.half_extent * near.max(0.0) / view.height as f32
    };
    let source_cells = (extent / finest).ceil();
    let wanted = if pixel > 0.0 { (extent / pixel).ceil() } else { source_cells };
    let cells = wanted.min(source_cells).clamp(16.0, AUTO_MAX_CELLS as f32) as u32;
    let h = extent / cells as f32;
    let merged_cells = ((bounds.max - bounds.min) / h + 2.0).ceil().element_product();
    let instance_cells: f64 =
        group.iter().map(|&i| scene.grid_of(&scene.volumes[i]).dims().element_product() as f64).sum();
    (f64::from(merged_cells) < 0.5 * instance_cells).then_some(MergeSettings {
        cells,
        min_instances,
        max_clumping: Some(AUTO_MAX_CLUMPING),
    })
}

/// The merged grid of the instances `group` at `cells` cells along its longest axis: its
/// dims, its cell edge and its lower corner. A cell of padding on every side, so that every
/// deposit lands inside.
fn merged_lattice(scene: &Scene, group: &[usize], cells: u32) -> (UVec3, f32, Vec3) {
    let bounds = group.iter().fold(Aabb::EMPTY, |b, &i| b.union(scene.volume_bounds(i)));
    let extent = (bounds.max - bounds.min).max(Vec3::splat(f32::MIN_POSITIVE));
    let h = extent.max_element() / cells as f32;
    let dims = ((extent / h).ceil().as_uvec3() + 2).max(UVec3::splat(2));
    (dims, h, bounds.min - h)
}

/// A group that [`merge_instances`] would merge, found without merging ([`planned`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// The instances, by index.
    pub instances: Vec<usize>,
    /// The merged grid's dims.
    pub dims: UVec3,
    /// Points deposited on it: each instance's cells at the mip level it is read from, `k³` a
    /// cell for cells `k` merged cells wide.
    pub deposits: u64,
    /// True when it carries an emission channel (12 B a cell more, and as much a thread while
    /// it is built).
    pub emits: bool,
}

/// The groups [`merge_instances`] would merge with `settings`, for estimates (a group refused
/// for its clumping is among them).
#[must_use]
pub fn planned(scene: &Scene, settings: &MergeSettings) -> Vec<Plan> {
    groups(scene, settings.min_instances)
        .into_iter()
        .map(|instances| {
            let (dims, h, _) = merged_lattice(scene, &instances, settings.cells);
            let emits = emits(scene, &instances);
            let deposits = instances
                .iter()
                .map(|&i| {
                    let v = &scene.volumes[i];
                    let fine = scene.grid_of(v).dims();
                    // The level `deposit` reads: the coarsest whose cells are at most `h`.
                    let coarsest = if emits { 0 } else { MERGE_LEVELS };
                    let level = lod::view_level(h, v.transform.cell_size(fine).max_element(), 1.0, coarsest);
                    let dims = (0..level).fold(fine, |d, _| (d + 1) / 2);
                    // Cells wider than `h` deposit `k³` points (`deposit`).
                    let k = (v.transform.cell_size(dims) / h).ceil().clamp(Vec3::ONE, Vec3::splat(8.0));
                    dims.as_u64vec3().element_product() * k.element_product() as u64
                })
                .sum();
            Plan { instances, dims, deposits, emits }
        })
        .collect()
}

/// The finest-to-coarsest levels the mip chains of merged grids hold beyond level 0.
const MERGE_LEVELS: u32 = 8;

/// One group's merged grid and what it measured.
struct MergedGroup {
    grid: Arc<Grid>,
    transform: Transform,
    non_empty: usize,
    clumping: f32,
}

/// The merged grid and transform of the instances `group`, its non-empty cells and its clumping;
/// with `emission`, the sources' material, its emission channel too.
fn merge_group(
    scene: &Scene,
    group: &[usize],
    chains: &[Option<MipChain>],
    cells: u32,
    emission: Option<&Material>,
) -> Result<MergedGroup, ModelError> {
    let (dims, h, lo) = merged_lattice(scene, group, cells);
    let n = (dims.x * dims.y * dims.z) as usize;
    // Per merged cell: the mass Σ ρ·V and the second moment Σ ρ²·V of the source cells
    // deposited on it, which give the clumping estimate.
    // One accumulator per thread (each the whole merged grid), not one per rayon task: a
    // grid of millions of cells costs more to allocate, zero and add up than to fill.
    // Instances in Morton order of their centres: consecutive deposits land on neighbouring
    // merged cells, which are then still in the cache (in the group's order, scattered over
    // the whole cloud, nearly every deposit missed it).
    let mut order = group.to_vec();
    let morton = |i: usize| {
        let c = ((scene.volumes[i].transform.to_world(Vec3::splat(0.5)) - lo) / h).as_uvec3().min(UVec3::splat(1023));
        // The 10 bits of a coordinate spread to every third bit.
        let spread = |mut x: u32| {
            x = (x | (x << 16)) & 0x0300_00ff;
            x = (x | (x << 8)) & 0x0300_f00f;
            x = (x | (x << 4)) & 0x030c_30c3;
            (x | (x << 2)) & 0x0924_9249
        };
        spread(c.x) | spread(c.y) << 1 | spread(c.z) << 2
    };
    order.sort_by_cached_key(|&i| morton(i));
    let per_thread = order.len().div_ceil(rayon::current_num_threads().max(1)).max(1);
    let emitted_len = if emission.is_some() { n } else { 0 };
    let (moments, emitted) = order
        .par_chunks(per_thread)
        .map(|chunk| {
            let mut acc = (vec![[0.0f32; 2]; n], vec![Vec3::ZERO; emitted_len]);
            for &i in chunk {
                let v = &scene.volumes[i];
                let chain = chains[v.grid].as_ref().expect("chains are built for every merged grid");
                deposit(v, chain, lo, h, dims, &mut acc.0, emission.map(|m| (m, acc.1.as_mut_slice())));
            }
            acc
        })
        .reduce_with(|mut a, b| {
            a.0.iter_mut().zip(&b.0).for_each(|(x, y)| {
                x[0] += y[0];
                x[1] += y[1];
            });
            a.1.iter_mut().zip(&b.1).for_each(|(x, y)| *x += *y);
            a
        })
        .unwrap_or_else(|| (vec![[0.0f32; 2]; n], vec![Vec3::ZERO; emitted_len]));
    let cell_volume = h * h * h;
    let clumping = clumping(&moments, cell_volume);
    let density: Vec<f32> = moments.iter().map(|&[m, _]| (m / cell_volume).max(0.0)).collect();
    let non_empty = density.iter().filter(|&&d| d > 0.0).count();
    let at = |e: ModelError| ModelError::new(format!("merge {}", e.path), e.reason);
    let mut grid = Grid::try_new(dims, density).map_err(at)?;
    if emission.is_some() {
        // Power over mass: the mass-weighted emission factor (0 where nothing landed).
        let e = emitted
            .into_iter()
            .zip(&moments)
            .map(|(p, &[m, _])| if m > 0.0 { (p / m).max(Vec3::ZERO) } else { Vec3::ZERO })
            .collect();
        grid = grid.with_emission(e).map_err(at)?;
    }
    let size = dims.as_vec3() * h;
    let transform = Transform::centred(lo + 0.5 * size, size, glam::Quat::IDENTITY);
    Ok(MergedGroup { grid: Arc::new(grid), transform, non_empty, clumping })
}

/// The clumping of a merged grid from its cells' moments `[Σ ρV, Σ ρ²V]` (cells of volume
/// `cell_volume`): the mass-weighted mean over cells of `1 − ρ̄² / mean(ρ²)`, the relative
/// variance of the source density within each merged cell (`mean(ρ²)` reads the source cells
/// as disjoint).
///
/// It is 0 where the density is constant on the merged cell's scale, also where sources
/// overlap (a cloud of particles: sums of overlapping sources only raise `ρ̄²`), and tends to
/// `1 − f` for isolated clumps filling the fraction `f` of a cell. Such clumps are what merging
/// gets wrong: spread over the cell they come out too opaque (the mean of `e^(−τ)` exceeds
/// `e^(−mean τ)`) and too blurred.
fn clumping(moments: &[[f32; 2]], cell_volume: f32) -> f32 {
    let (mut weighted, mut mass) = (0.0f64, 0.0f64);
    for &[m, m2] in moments {
        if m <= 0.0 || m2 <= 0.0 {
            continue;
        }
        let fill = (f64::from(m) * f64::from(m) / (f64::from(m2) * f64::from(cell_volume))).min(1.0);
        weighted += f64::from(m) * (1.0 - fill);
        mass += f64::from(m);
    }
    if mass > 0.0 { (weighted / mass) as f32 } else { 0.0 }
}

/// Adds volume `v`'s mass and second moment (`[Σ ρV, Σ ρ²V]`), from the coarsest level of
/// `chain` whose cells are at most one merged cell `h`, trilinearly onto the merged cells
/// (`dims`, corner `lo`); with `emitted`, its material and power accumulators, from level 0 and
/// the mass times each source cell's emission factor too.
fn deposit(
    v: &Volume,
    chain: &MipChain,
    lo: Vec3,
    h: f32,
    dims: UVec3,
    acc: &mut [[f32; 2]],
    emitted: Option<(&Material, &mut [Vec3])>,
) {
    let fine = v.transform.cell_size(chain.levels()[0].dims());
    // Emitters from level 0: a coarser level averages the temperature, and the map of the
    // average is not the average of the map.
    let coarsest = if emitted.is_some() { 0 } else { chain.levels().len() as u32 - 1 };
    let level = lod::view_level(h, fine.max_element(), 1.0, coarsest) as usize;
    let grid = &chain.levels()[level];
    let gd = grid.dims();
    let cell_volume = v.transform.cell_size(gd).element_product();
    let k = v.density_scale * cell_volume;
    let d = grid.density();
    // Merged-cell coordinates (relative to cell centres) are affine in the source cell's
    // index: stepped, not transformed per cell.
    let at = |c: UVec3| (v.transform.to_world(cell_centre(gd, c)) - lo) / h - 0.5;
    let origin = at(UVec3::ZERO);
    let [sx, sy, sz] = [UVec3::X, UVec3::Y, UVec3::Z].map(|axis| at(axis) - origin);
    // The padding keeps every corner inside; the clamp only guards rounding at the edges.
    let last = (dims.as_ivec3() - 2).max(glam::IVec3::ZERO);
    let (row, slab) = (dims.x as usize, (dims.x * dims.y) as usize);
    // Adds mass `m`, second moment `m2` and power at merged-cell coordinates `g`, trilinearly.
    // Points lie inside the bounds, at least half a merged cell from the padded corner, so
    // `g > 0` and truncation is the floor (and no libm call).
    let (material, mut powers) = emitted.map_or((None, None), |(m, e)| (Some(m), Some(e)));
    let mut add_point = |g: Vec3, m: f32, m2: f32, power: Option<Vec3>| {
        let base = g.as_ivec3();
        let f = g - base.as_vec3();
        let b = base.clamp(glam::IVec3::ZERO, last).as_uvec3();
        let i0 = (b.z as usize * dims.y as usize + b.y as usize) * row + b.x as usize;
        let (wx, wy, wz) = ([1.0 - f.x, f.x], [1.0 - f.y, f.y], [1.0 - f.z, f.z]);
        for (dz, wz) in wz.into_iter().enumerate() {
            for (dy, wy) in wy.into_iter().enumerate() {
                let j = i0 + dz * slab + dy * row;
                let w = wz * wy;
                for (dx, wx) in wx.into_iter().enumerate() {
                    let cell = &mut acc[j + dx];
                    cell[0] += m * w * wx;
                    cell[1] += m2 * w * wx;
                    if let (Some(p), Some(e)) = (power, powers.as_mut()) {
                        e[j + dx] += p * (w * wx);
                    }
                }
            }
        }
    };
    // A source cell wider than a merged cell would put its mass on the merged cells around its
    // centre only, leaving the ones between source centres empty (a comb of holes): it is
    // spread over its own extent instead, as `k` points a side at the centres of its `k³`
    // sub-cells (`k` = its extent in merged cells, rounded up, at most 8), each weighted by the
    // source's trilinear field there (what its splats draw), so that the cell's mass keeps the
    // field's slope across it rather than a box.
    let points = |a: Vec3| (a.length().ceil() as i32).clamp(1, 8);
    let (kx, ky, kz) = (points(sx), points(sy), points(sz));
    let sub: Vec<(Vec3, Vec3)> = if kx * ky * kz == 1 {
        Vec::new()
    } else {
        let at = |j: i32, k: i32| (j as f32 + 0.5) / k as f32 - 0.5;
        (0..kz)
            .flat_map(|z| (0..ky).flat_map(move |y| (0..kx).map(move |x| (x, y, z))))
            .map(|(x, y, z)| {
                let o = Vec3::new(at(x, kx), at(y, ky), at(z, kz));
                (o.x * sx + o.y * sy + o.z * sz, o)
            })
            .collect()
    };
    // The source's trilinear field at cell `c` offset by `o` (cell units, |o| < ½), 0 outside:
    // `scene::volume::trilinear` with its neighbours known from the offset's signs, which here,
    // at k³ points a cell, keeps the merge 1.5× faster (the explosion's: 6.2 s against 9.0–9.5 s);
    // the neighbours are read once a cell for all its points, and the corners' weights once.
    let rho_at = |c: glam::IVec3| {
        if c.cmplt(glam::IVec3::ZERO).any() || c.cmpge(gd.as_ivec3()).any() {
            0.0
        } else {
            d[((c.z as u32 * gd.y + c.y as u32) * gd.x + c.x as u32) as usize]
        }
    };
    // Each sub-point's eight trilinear corners, as indices into the cell's 3×3×3 neighbourhood
    // (`x + 3y + 9z`, the cell itself at 13), and their weights: the same for every cell.
    let corners: Vec<[(usize, f32); 8]> = sub
        .iter()
        .map(|&(_, o)| {
            let step = glam::IVec3::new(o.x.signum() as i32, o.y.signum() as i32, o.z.signum() as i32);
            let a = o.abs();
            core::array::from_fn(|corner| {
                let pick = glam::IVec3::new(corner as i32 & 1, (corner as i32 >> 1) & 1, corner as i32 >> 2);
                let w = Vec3::select(pick.cmpeq(glam::IVec3::ZERO), Vec3::ONE - a, a).element_product();
                let n = pick * step + 1;
                ((n.x + 3 * n.y + 9 * n.z) as usize, w)
            })
        })
        .collect();
    // The 27 densities around cell `c` (0 outside the grid).
    let (row_len, slab_len) = (gd.x as usize, (gd.x * gd.y) as usize);
    let neighbourhood = |c: glam::IVec3| -> [f32; 27] {
        if c.cmpge(glam::IVec3::ONE).all() && c.cmplt(gd.as_ivec3() - 1).all() {
            let centre = (c.z as usize * gd.y as usize + c.y as usize) * row_len + c.x as usize;
            core::array::from_fn(|k| {
                let (x, y, z) = (k % 3, (k / 3) % 3, k / 9);
                d[centre + z * slab_len + y * row_len + x - slab_len - row_len - 1]
            })
        } else {
            core::array::from_fn(|k| rho_at(c + glam::IVec3::new(k as i32 % 3, (k as i32 / 3) % 3, k as i32 / 9) - 1))
        }
    };
    let mut weights = vec![0.0f32; sub.len()];
    let mut i = 0;
    for z in 0..gd.z {
        for y in 0..gd.y {
            let start = origin + y as f32 * sy + z as f32 * sz;
            for x in 0..gd.x {
                let rho = d[i];
                i += 1;
                if rho <= 0.0 {
                    continue;
                }
                let m = k * rho;
                let m2 = m * v.density_scale * rho;
                let power = material.map(|material| m * cell_emission(material, grid, i - 1));
                let centre = start + x as f32 * sx;
                if sub.is_empty() {
                    add_point(centre, m, m2, power);
                } else {
                    // The cell's mass, shaped within it by the trilinear field the splats draw.
                    let around = neighbourhood(glam::IVec3::new(x as i32, y as i32, z as i32));
                    for (w, corners) in weights.iter_mut().zip(&corners) {
                        *w = corners.iter().fold(0.0, |sum, &(k, w)| sum + w * around[k]).max(0.0);
                    }
                    let total: f32 = weights.iter().sum();
                    let n = sub.len() as f32;
                    for (&w, &(g, _)) in weights.iter().zip(&sub) {
                        let w = if total > 0.0 { w / total } else { 1.0 / n };
                        add_point(centre + g, m * w, m2 * w, power.map(|p| p * w));
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_scenes;

    fn mass(scene: &Scene) -> f64 {
        scene
            .volumes
            .iter()
            .map(|v| {
                let g = scene.grid_of(v);
                let cell = f64::from(v.transform.cell_size(g.dims()).element_product());
                g.density().iter().map(|&d| f64::from(d) * cell * f64::from(v.density_scale)).sum::<f64>()
            })
            .sum()
    }

    #[test]
    fn merging_keeps_the_mass() {
        let s = test_scenes::many_boxes(300, 32, 32);
        for cells in [4, 16, 64] {
            let (m, stats) = merge_instances(&s, &MergeSettings::with_cells(cells)).unwrap();
            assert_eq!(stats.instances, 300);
            assert_eq!(m.volumes.len(), s.volumes.len() - 300 + stats.groups);
            let (a, b) = (mass(&s), mass(&m));
            assert!((a - b).abs() < 1e-4 * a, "{cells} cells: mass {b} vs {a}");
            m.validate().unwrap();
        }
    }

    /// Temperature-mapped instances merge into one grid whose emitted power `Σ ρ·Ie·V` is the
    /// sources' (the map applied at the source cells), drawn with the derived absorbing-emissive
    /// material, also by the automatic merge.
    #[test]
    fn merging_keeps_the_emitted_power() {
        let s = test_scenes::glowing_boxes(300, 32, 32);
        s.validate().unwrap();
        let power = |scene: &Scene| -> f64 {
            scene
                .volumes
                .iter()
                .map(|v| {
                    let (g, m) = (scene.grid_of(v), scene.material_of(v));
                    let cell = f64::from(v.transform.cell_size(g.dims()).element_product() * v.density_scale);
                    (0..g.len())
                        .map(|i| f64::from(g.density()[i] * cell_emission(m, g, i).element_sum()) * cell)
                        .sum::<f64>()
                })
                .sum()
        };
        let (m, stats) = merge_instances(&s, &MergeSettings::with_cells(32)).unwrap();
        assert_eq!((stats.groups, stats.instances, m.volumes.len()), (1, 300, 1));
        m.validate().unwrap();
        let merged = &m.volumes[0];
        assert_eq!(m.material_of(merged).kind, MaterialKind::AbsorbingEmissive);
        assert!(m.grid_of(merged).emission().is_some() && m.grid_of(merged).temperature().is_none());
        let (a, b) = (power(&s), power(&m));
        assert!(a > 0.0 && (a - b).abs() < 1e-4 * a, "power {b} vs {a}");
        assert!(auto_merge(&s, [32, 32]).is_some(), "the automatic merge takes emitters too");
    }

    /// Source cells about 2.4 merged cells wide are spread over their extent: every merged
    /// cell well inside the boxes holds density (deposited at the source centres alone, the
    /// merged cells between them stay empty), and the mass is kept.
    #[test]
    fn wide_source_cells_leave_no_holes() {
        let mut s = test_scenes::many_boxes(16, 32, 32);
        s.grids[0] = Arc::new(Grid::try_new(UVec3::splat(4), vec![1.0; 64]).unwrap());
        for v in &mut s.volumes {
            v.transform = Transform::centred(Vec3::ZERO, Vec3::ONE, glam::Quat::IDENTITY);
        }
        let (m, stats) = merge_instances(&s, &MergeSettings::with_cells(12)).unwrap();
        assert_eq!(stats.groups, 1);
        let (a, b) = (mass(&s), mass(&m));
        assert!((a - b).abs() < 1e-4 * a, "mass {b} vs {a}");
        let v = &m.volumes[0];
        let g = m.grid_of(v);
        let mut inside = 0;
        for (i, &d) in g.density().iter().enumerate() {
            let c = crate::lit::cell_coords(g.dims(), i as u32);
            let x = v.transform.to_world(cell_centre(g.dims(), c));
            if x.abs().max_element() < 0.4 {
                inside += 1;
                assert!(d > 0.0, "an empty merged cell at {x} inside the boxes");
            }
        }
        assert!(inside > 200, "{inside} merged cells inside");
    }

    #[test]
    fn small_groups_and_bad_sizes_are_left_alone() {
        let s = test_scenes::many_boxes(10, 32, 32);
        let (m, stats) = merge_instances(&s, &MergeSettings::with_cells(8)).unwrap();
        assert_eq!((stats.groups, m.volumes.len()), (0, s.volumes.len()));
        let e = merge_instances(&s, &MergeSettings::with_cells(1)).unwrap_err();
        assert!(e.to_string().contains("merge.cells"), "{e}");
    }
}

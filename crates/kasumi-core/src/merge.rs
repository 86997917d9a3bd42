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
//! per-voxel temperature, emission or normals, which a sum does not keep) becomes one
//! axis-aligned grid over the group's bounds, with [`MergeSettings::cells`] cells along its
//! longest axis. Pure emitters are never merged: they are thin (a lightning channel).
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
//! **What it loses** is detail below the merged cell: each particle's own soft edge and noise,
//! and, in sparse media, the clumping that makes a clump more transparent than its mass spread
//! out (`exp(−τ)` averages above `exp(−mean τ)`): merged clumps come out too opaque. Hence
//! merging is chosen, not automatic: `kasumi render --merge`, the viewer for scenes of many
//! voxels. Its error is measured against the reference like
//! any other level of detail (docs/lod.md §5).
//!
//! Sources: Ota et al. 2002 (the seed paper: clouds from many small 3D textures, whose level of
//! detail they note is easy); the cloud-in-cell deposit of particle-mesh methods (Hockney &
//! Eastwood, "Computer Simulation Using Particles", 1981), mass-preserving by construction.

use std::sync::Arc;

use glam::{UVec3, Vec3};
use rayon::prelude::*;

use crate::lod::MipChain;
use crate::scene::volume::cell_centre;
use crate::scene::{Aabb, Grid, Scene, Transform, Volume};
use crate::{ModelError, lod};

/// How instances are merged.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MergeSettings {
    /// Cells of each merged grid along the longest axis of its group's bounds (2..=1024).
    pub cells: u32,
    /// Groups of fewer instances stay as they are.
    pub min_instances: usize,
}

impl MergeSettings {
    /// `cells` cells along the longest axis, groups of at least 16 instances.
    #[must_use]
    pub fn with_cells(cells: u32) -> Self {
        Self { cells, min_instances: 16 }
    }
}

/// What [`merge_instances`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MergeStats {
    /// Merged grids made.
    pub groups: usize,
    /// Instances they replace.
    pub instances: usize,
    /// Non-empty cells of the merged grids.
    pub cells: usize,
}

/// `scene` with every group of at least `settings.min_instances` instances of one material
/// (their grids holding density only) replaced by one merged grid; the other instances are
/// kept, in order, before the merged ones.
pub fn merge_instances(scene: &Scene, settings: &MergeSettings) -> Result<(Scene, MergeStats), ModelError> {
    if !(2..=1024).contains(&settings.cells) {
        return Err(ModelError::new(
            "merge.cells".to_owned(),
            format!("{} cells: use 2 to 1024 cells along the longest axis", settings.cells),
        ));
    }
    // Pure emitters (a lightning bolt's segments) are thin: a sum over coarse cells would
    // spread the channel, so they keep their own grids and levels.
    let mergeable = |v: &Volume| {
        let g = scene.grid_of(v);
        scene.material_of(v).absorbs() && g.temperature().is_none() && g.emission().is_none() && g.normals().is_none()
    };
    let mut groups: Vec<Vec<usize>> = vec![Vec::new(); scene.materials.len()];
    for (i, v) in scene.volumes.iter().enumerate() {
        if mergeable(v) {
            groups[v.material].push(i);
        }
    }
    groups.retain(|g| g.len() >= settings.min_instances.max(2));
    let mut merged = vec![false; scene.volumes.len()];
    for &i in groups.iter().flatten() {
        merged[i] = true;
    }
    let mut out = Scene {
        grids: Vec::new(),
        materials: scene.materials.clone(),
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
        let slot = *grid_slot[v.grid].get_or_insert_with(|| {
            out.grids.push(scene.grids[v.grid].clone());
            out.grids.len() - 1
        });
        out.volumes.push(Volume { grid: slot, ..v.clone() });
    }
    let mut chains: Vec<Option<MipChain>> = vec![None; scene.grids.len()];
    let mut stats = MergeStats::default();
    for group in &groups {
        for &i in group {
            let g = scene.volumes[i].grid;
            if chains[g].is_none() {
                chains[g] = Some(MipChain::build(scene.grids[g].clone(), 8).map_err(|e| {
                    ModelError::new(format!("grids[{g}] (mip level for merging) {}", e.path), e.reason)
                })?);
            }
        }
        let (volume, cells) = merge_group(scene, group, &chains, settings.cells)?;
        out.grids.push(volume.0);
        let material = scene.volumes[group[0]].material;
        out.volumes.push(Volume {
            name: format!("merged {} ({} instances)", scene.materials[material].name, group.len()),
            grid: out.grids.len() - 1,
            material,
            transform: volume.1,
            density_scale: 1.0,
        });
        stats.groups += 1;
        stats.instances += group.len();
        stats.cells += cells;
    }
    Ok((out, stats))
}

/// The merged grid and transform of the instances `group`, and its non-empty cells.
fn merge_group(
    scene: &Scene,
    group: &[usize],
    chains: &[Option<MipChain>],
    cells: u32,
) -> Result<((Arc<Grid>, Transform), usize), ModelError> {
    let bounds = group.iter().fold(Aabb::EMPTY, |b, &i| b.union(scene.volume_bounds(i)));
    let extent = (bounds.max - bounds.min).max(Vec3::splat(f32::MIN_POSITIVE));
    let h = extent.max_element() / cells as f32;
    // A cell of padding on every side: every deposit lands inside.
    let dims = ((extent / h).ceil().as_uvec3() + 2).max(UVec3::splat(2));
    let lo = bounds.min - h;
    let n = (dims.x * dims.y * dims.z) as usize;
    let mass = group
        .par_iter()
        .fold(
            || vec![0.0f32; n],
            |mut acc, &i| {
                let v = &scene.volumes[i];
                let chain = chains[v.grid].as_ref().expect("chains are built for every merged grid");
                deposit(v, chain, lo, h, dims, &mut acc);
                acc
            },
        )
        .reduce(
            || vec![0.0f32; n],
            |mut a, b| {
                a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
                a
            },
        );
    let inv_volume = 1.0 / (h * h * h);
    let density: Vec<f32> = mass.into_iter().map(|m| (m * inv_volume).max(0.0)).collect();
    let non_empty = density.iter().filter(|&&d| d > 0.0).count();
    let grid = Grid::try_new(dims, density).map_err(|e| ModelError::new(format!("merge {}", e.path), e.reason))?;
    let size = dims.as_vec3() * h;
    Ok(((Arc::new(grid), Transform::centred(lo + 0.5 * size, size, glam::Quat::IDENTITY)), non_empty))
}

/// Adds volume `v`'s mass, from the coarsest level of `chain` whose cells are at most one
/// merged cell `h`, trilinearly onto the merged cells (`dims`, corner `lo`).
fn deposit(v: &Volume, chain: &MipChain, lo: Vec3, h: f32, dims: UVec3, acc: &mut [f32]) {
    let fine = v.transform.cell_size(chain.levels()[0].dims());
    let level = lod::view_level(h, fine.max_element(), 1.0, chain.levels().len() as u32 - 1) as usize;
    let grid = &chain.levels()[level];
    let gd = grid.dims();
    let cell_volume = v.transform.cell_size(gd).element_product();
    let k = v.density_scale * cell_volume;
    let d = grid.density();
    let max = dims.as_ivec3() - 1;
    for z in 0..gd.z {
        for y in 0..gd.y {
            for x in 0..gd.x {
                let c = UVec3::new(x, y, z);
                let rho = d[grid.index(c)];
                if rho <= 0.0 {
                    continue;
                }
                let m = k * rho;
                // Merged-cell coordinates of the centre, relative to cell centres.
                let g = (v.transform.to_world(cell_centre(gd, c)) - lo) / h - 0.5;
                let base = g.floor();
                let f = g - base;
                let b = base.as_ivec3();
                for corner in 0..8 {
                    let o = glam::IVec3::new(corner & 1, (corner >> 1) & 1, (corner >> 2) & 1);
                    let w = Vec3::select(o.cmpeq(glam::IVec3::ZERO), Vec3::ONE - f, f).element_product();
                    let p = (b + o).clamp(glam::IVec3::ZERO, max).as_uvec3();
                    acc[((p.z * dims.y + p.y) * dims.x + p.x) as usize] += m * w;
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

    #[test]
    fn small_groups_and_bad_sizes_are_left_alone() {
        let s = test_scenes::many_boxes(10, 32, 32);
        let (m, stats) = merge_instances(&s, &MergeSettings::with_cells(8)).unwrap();
        assert_eq!((stats.groups, m.volumes.len()), (0, s.volumes.len()));
        let e = merge_instances(&s, &MergeSettings::with_cells(1)).unwrap_err();
        assert!(e.to_string().contains("merge.cells"), "{e}");
    }
}

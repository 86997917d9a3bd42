//! Lit volumes: the view-independent output of the light pass, kept per volume instance.
//!
//! The light pass ([`crate::light_pass`]) computes, for every non-empty voxel of every lit
//! volume and every light, the shadow transmittance `Ti` at the voxel's centre. The view pass
//! multiplies it by the unshadowed `Li` (the irradiance, or `I/r²` at the voxel for a point
//! light) when it shades, so a camera move or zoom need not rerun the light pass
//! ([`crate::lod::LightLevels`]), and a point
//! light's `1/r²` is exact at whatever position the view pass samples.
//!
//! ## Memory
//!
//! A cloud is ~75,000 instances of a few 16³ templates (docs/model.md §3.9). Everything
//! that depends only on the grid is shared by its instances: the [`Occupancy`] (the sorted
//! linear indices of the non-empty cells; the *rank* of a cell in it is its record number).
//! Per instance and light only one `u16` per non-empty cell is stored: the transmittance as
//! unsigned normalised 16-bit (absolute error ≤ 7.7·10⁻⁶, far below the method's own). An
//! instance of a 16³ template that is half empty costs 4 KiB per light; empty cells cost
//! nothing and are never drawn.
//!
//! ## Sampling by position
//!
//! [`LitScene::sample_transmittance`] interpolates trilinearly between the records of the
//! eight cells around a point, renormalising the weights over the cells that have a record
//! (empty cells have no transmittance of their own). At a cell centre it returns that cell's
//! record, which is what the view pass uses when it draws the light pass's level.

use std::sync::Arc;

use glam::{UVec3, Vec3};
use rayon::prelude::*;

use crate::scene::{Grid, Scene};

/// The non-empty cells of one grid, shared by every instance of it.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Occupancy {
    cells: Vec<u32>,
    /// Per row of cells along x (`y + z·ny`), the rank of its first non-empty cell; one more
    /// entry holds the count. What [`Occupancy::face_neighbours`] searches within.
    row_starts: Vec<u32>,
}

impl Occupancy {
    /// The cells of `grid` with density > 0, in linear-index order (`x` fastest).
    #[must_use]
    pub fn of(grid: &Grid) -> Self {
        let cells: Vec<u32> =
            grid.density().iter().enumerate().filter(|(_, d)| **d > 0.0).map(|(i, _)| i as u32).collect();
        let dims = grid.dims();
        let rows = (dims.y * dims.z) as usize;
        let mut row_starts = vec![0u32; rows + 1];
        for &c in &cells {
            row_starts[(c / dims.x) as usize + 1] += 1;
        }
        for r in 0..rows {
            row_starts[r + 1] += row_starts[r];
        }
        Self { cells, row_starts }
    }

    /// Linear indices of the non-empty cells, ascending.
    #[must_use]
    pub fn cells(&self) -> &[u32] {
        &self.cells
    }

    /// Number of non-empty cells.
    #[must_use]
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// True when the grid is all zero.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Rank (record number) of linear cell index `cell`, `None` when the cell is empty.
    #[must_use]
    pub fn rank_of(&self, cell: u32) -> Option<usize> {
        self.cells.binary_search(&cell).ok()
    }

    /// Ranks of the six face neighbours of the cell of rank `rank` (coordinates `c`, grid
    /// `dims`, the grid this occupancy was made of), as `[−x, +x, −y, +y, −z, +z]`; `None` where
    /// a neighbour is empty or outside. The x neighbours are the adjacent ranks; the others are
    /// searched within their own row (a full row is read directly).
    #[must_use]
    pub fn face_neighbours(&self, rank: usize, c: UVec3, dims: UVec3) -> [Option<usize>; 6] {
        let cell = self.cells[rank];
        let mut out = [None; 6];
        if c.x > 0 && rank > 0 && self.cells[rank - 1] == cell - 1 {
            out[0] = Some(rank - 1);
        }
        if c.x + 1 < dims.x && self.cells.get(rank + 1) == Some(&(cell + 1)) {
            out[1] = Some(rank + 1);
        }
        let row = (cell / dims.x) as usize;
        let in_row = |r: usize| {
            let (a, b) = (self.row_starts[r] as usize, self.row_starts[r + 1] as usize);
            if b - a == dims.x as usize {
                return Some(a + c.x as usize);
            }
            self.cells[a..b].binary_search(&(r as u32 * dims.x + c.x)).ok().map(|i| a + i)
        };
        let ny = dims.y as usize;
        if c.y > 0 {
            out[2] = in_row(row - 1);
        }
        if c.y + 1 < dims.y {
            out[3] = in_row(row + 1);
        }
        if c.z > 0 {
            out[4] = in_row(row - ny);
        }
        if c.z + 1 < dims.z {
            out[5] = in_row(row + ny);
        }
        out
    }
}

/// Integer coordinates of linear cell index `i` in a grid of `dims`.
#[must_use]
pub fn cell_coords(dims: UVec3, i: u32) -> UVec3 {
    UVec3::new(i % dims.x, (i / dims.x) % dims.y, i / (dims.x * dims.y))
}

/// The light pass's result for a whole scene: shared occupancies and per-instance shadow
/// transmittances.
#[derive(Clone, Debug, PartialEq)]
pub struct LitScene {
    occupancy: Vec<Arc<Occupancy>>,
    light_count: usize,
    /// Per volume: `transmittance[rank · light_count + light]`, unorm16; empty for volumes the
    /// light pass does not visit (unlit materials).
    transmittance: Vec<Vec<u16>>,
}

/// Encodes a transmittance in `[0, 1]` as unorm16.
#[must_use]
pub(crate) fn encode_transmittance(t: f32) -> u16 {
    (t.clamp(0.0, 1.0) * 65535.0 + 0.5) as u16
}

/// Decodes a unorm16 transmittance.
#[must_use]
pub(crate) fn decode_transmittance(v: u16) -> f32 {
    f32::from(v) * (1.0 / 65535.0)
}

impl LitScene {
    /// Occupancies of all grids and, for every lit volume, records with `T = 1` (unshadowed)
    /// for each light: the state before the first light pass.
    #[must_use]
    pub fn new(scene: &Scene) -> Self {
        let occupancy: Vec<Arc<Occupancy>> = scene.grids.par_iter().map(|g| Arc::new(Occupancy::of(g))).collect();
        let light_count = scene.lights.len();
        let transmittance = scene
            .volumes
            .iter()
            .map(|v| {
                if crate::shading::is_lit(scene.material_of(v)) {
                    vec![u16::MAX; occupancy[v.grid].len() * light_count]
                } else {
                    Vec::new()
                }
            })
            .collect();
        Self { occupancy, light_count, transmittance }
    }

    /// Occupancy of grid `grid`.
    #[must_use]
    pub fn occupancy(&self, grid: usize) -> &Occupancy {
        &self.occupancy[grid]
    }

    /// Occupancy of grid `grid`, shared.
    #[must_use]
    pub(crate) fn occupancy_shared(&self, grid: usize) -> &Arc<Occupancy> {
        &self.occupancy[grid]
    }

    /// Number of lights the records hold.
    #[must_use]
    pub fn light_count(&self) -> usize {
        self.light_count
    }

    /// True when volume `volume` carries transmittance records (its material is lit).
    #[must_use]
    pub fn is_lit(&self, volume: usize) -> bool {
        !self.transmittance[volume].is_empty()
    }

    /// Shadow transmittance of light `light` at the centre of the cell of rank `rank` of lit
    /// volume `volume`.
    #[must_use]
    pub fn transmittance(&self, volume: usize, rank: usize, light: usize) -> f32 {
        decode_transmittance(self.transmittance[volume][rank * self.light_count + light])
    }

    /// Sets one record (the light pass writes through this).
    pub(crate) fn set_transmittance(&mut self, volume: usize, rank: usize, light: usize, t: f32) {
        self.transmittance[volume][rank * self.light_count + light] = encode_transmittance(t);
    }

    /// Shadow transmittance of light `light` at unit-cube position `u` of lit volume `volume`,
    /// trilinear over the records of the surrounding cells (weights renormalised over the
    /// non-empty ones); 1 where no non-empty cell is near.
    #[must_use]
    pub fn sample_transmittance(&self, scene: &Scene, volume: usize, u: Vec3, light: usize) -> f32 {
        let mut out = vec![1.0; self.light_count];
        self.sample_transmittances(scene, volume, u, &mut out);
        out[light]
    }

    /// [`Self::sample_transmittance`] of every light at once into `out` (one per light): the
    /// eight cells are looked up once.
    pub(crate) fn sample_transmittances(&self, scene: &Scene, volume: usize, u: Vec3, out: &mut [f32]) {
        let v = &scene.volumes[volume];
        let dims = scene.grid_of(v).dims();
        let occ = &self.occupancy[v.grid];
        let g = u * dims.as_vec3() - 0.5;
        let base = g.floor();
        let f = g - base;
        out.fill(0.0);
        let mut wsum = 0.0f32;
        for corner in 0..8u32 {
            let d = UVec3::new(corner & 1, (corner >> 1) & 1, (corner >> 2) & 1);
            let c = base + d.as_vec3();
            if c.min_element() < 0.0 || c.cmpge(dims.as_vec3()).any() {
                continue;
            }
            let w = Vec3::select(d.cmpeq(UVec3::ZERO), 1.0 - f, f).element_product();
            let cell = c.as_uvec3();
            let index = (cell.z * dims.y + cell.y) * dims.x + cell.x;
            if let Some(rank) = occ.rank_of(index)
                && w > 0.0
            {
                for (l, o) in out.iter_mut().enumerate() {
                    *o += w * self.transmittance(volume, rank, l);
                }
                wsum += w;
            }
        }
        if wsum > 0.0 {
            out.iter_mut().for_each(|o| *o /= wsum);
        } else {
            out.fill(1.0);
        }
    }

    /// The density-weighted mean transmittance of every light over the non-empty cells
    /// `lo ..< hi` (clipped to the grid) of lit volume `volume` into `out`: what a coarser
    /// cell made of those cells receives. False (and `out` untouched) when they are all empty.
    pub(crate) fn average_transmittances(
        &self,
        scene: &Scene,
        volume: usize,
        lo: UVec3,
        hi: UVec3,
        out: &mut [f32],
    ) -> bool {
        let v = &scene.volumes[volume];
        let grid = scene.grid_of(v);
        let dims = grid.dims();
        let occ = &self.occupancy[v.grid];
        let hi = hi.min(dims);
        let mut wsum = 0.0f32;
        out.fill(0.0);
        for z in lo.z..hi.z {
            for y in lo.y..hi.y {
                for x in lo.x..hi.x {
                    let index = (z * dims.y + y) * dims.x + x;
                    let w = grid.density()[index as usize];
                    if w <= 0.0 {
                        continue;
                    }
                    let Some(rank) = occ.rank_of(index) else { continue };
                    for (l, o) in out.iter_mut().enumerate() {
                        *o += w * self.transmittance(volume, rank, l);
                    }
                    wsum += w;
                }
            }
        }
        if wsum <= 0.0 {
            return false;
        }
        out.iter_mut().for_each(|o| *o /= wsum);
        true
    }

    /// Bytes held by the per-instance records (the occupancies are shared and not counted).
    #[must_use]
    pub fn record_bytes(&self) -> usize {
        self.transmittance.iter().map(|t| t.len() * size_of::<u16>()).sum()
    }
}

#[cfg(test)]
mod tests {
    use glam::UVec3;

    use super::{Occupancy, cell_coords};
    use crate::scene::Grid;

    /// The windowed searches find exactly the neighbours a full search of the occupancy finds.
    #[test]
    fn face_neighbours_match_a_full_search() {
        let dims = UVec3::new(5, 4, 3);
        let n = (dims.x * dims.y * dims.z) as usize;
        // About half the cells empty, in a fixed irregular pattern.
        let density = (0..n).map(|i| if (i * 7 + i / 5) % 3 == 0 { 0.0 } else { 1.0 }).collect();
        let occ = Occupancy::of(&Grid::try_new(dims, density).unwrap());
        for (rank, &cell) in occ.cells().iter().enumerate() {
            let c = cell_coords(dims, cell);
            let want: [Option<usize>; 6] = std::array::from_fn(|k| {
                let step = glam::IVec3::AXES[k / 2] * if k % 2 == 0 { -1 } else { 1 };
                let m = c.as_ivec3() + step;
                if m.min_element() < 0 || m.cmpge(dims.as_ivec3()).any() {
                    return None;
                }
                let m = m.as_uvec3();
                occ.rank_of((m.z * dims.y + m.y) * dims.x + m.x)
            });
            assert_eq!(occ.face_neighbours(rank, c, dims), want, "cell {c}");
        }
    }
}

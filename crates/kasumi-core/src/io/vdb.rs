//! OpenVDB `.vdb` grids (and, through [`super::nanovdb`], NanoVDB `.nvdb` grids) as kasumi
//! density grids.
//!
//! # What is read
//!
//! The subset real files use: OpenVDB file versions 222–224 (OpenVDB 3 and later), float and
//! double scalar grids of the standard `5_4_3` tree, stored as half or full floats,
//! uncompressed, zip (zlib) or Blosc (LZ4 or zlib inside), with active-mask compression and
//! its per-node flags (`NO_MASK_OR_INACTIVE_VALS` … `NO_MASK_AND_ALL_VALS`). Tiles (blocks
//! stored as one value, from 8³ to 4096³ voxels) are expanded (into constant bricks in the
//! sparse layout), and the background value fills whatever the tree does not store. The index-to-world transform is read for
//! `UniformScaleMap`, `ScaleMap`, `UniformScaleTranslateMap`, `ScaleTranslateMap`,
//! `TranslationMap` and axis-aligned `AffineMap`s; other maps (rotations, frustums) are
//! refused with their name. Level sets are refused unless converted
//! ([`LoadOptions::fog_from_level_set`]); point grids and vector grids are refused with a
//! message saying what the file holds.
//!
//! # Voxel centres
//!
//! OpenVDB (and NanoVDB) put the centre of voxel `(i, j, k)` at the integer index point
//! `(i, j, k)`; its world position is `scale ⊙ (i, j, k) + translation`. A kasumi grid is
//! cell-centred in its unit cube (see [`crate::scene::volume`]). The loader takes the
//! *active bounding box* `[min, max]` (inclusive, over active voxels and active tiles) and
//! makes each of its voxels one cell: `dims = max − min + 1`, cell `c` holds voxel
//! `min + c`, and its centre `u = (c + ½) / dims` lies at index `min − ½ + u · dims`, which is
//! exactly the voxel's integer index. The grid's unit cube therefore spans the index box
//! `[min − ½, max + ½]`, whose world image is [`Density::world_min`] … [`Density::world_max`];
//! placing a volume with that corner and size reproduces the file's placement exactly.
//! Index axes stay axes: kasumi `x, y, z` are OpenVDB `i, j, k`.
//!
//! Values outside the active box are dropped (kasumi's field is zero outside its box); inside
//! it, every cell gets the value the tree holds there (leaf values, active or not, then tile
//! values, then the background), as OpenVDB's accessors would return.
//!
//! # Layouts
//!
//! [`load_density`] makes the active box one dense grid ([`Density`]). [`load`] can keep the
//! grid sparse instead ([`Bricks`]): the box is cut into the 8³ blocks of OpenVDB's leaves
//! (aligned to multiples of 8 in index space, cut by the box at its faces), and only blocks
//! that hold a non-zero value are kept — leaves with all 512 values, tiles as constant bricks.
//! Each brick becomes a volume of its own, with the grid's material, placed over its cells of
//! the box, so a mostly empty 1000³ grid costs what its leaves cost.
//!
//! **Why this is exact.** A volume's density is the trilinear interpolation of its grid
//! padded with one cell of zeros, `ρ(x) = Σᵢ vᵢ·tent³(x − cᵢ)` over its cells `i` (centres
//! `cᵢ`, one cell wide tents), which is linear in the cell values. The renderers sum over
//! volumes: extinction `σt = Σₖ γₖ·ρₖ`, shadows `σ't = Σₖ γₖ·ρ'ₖ` with
//! `ρ'ₖ = trilinear(c(sₖ·vᵢ))` (the attenuation curve applied per cell, after the density
//! scale `sₖ`, with `c(0) = 0`), and per-cell emission and temperature enter as
//! `γ·trilinear(ρᵢ·Ieᵢ)` (`shading::emission_at`), again a sum over cells. So cutting
//! the cells into disjoint bricks, each a volume with the same material, leaves every one of
//! these fields unchanged: a brick's tents are the whole grid's tents of its cells, no apron
//! of neighbour cells is needed, and the cells left out are zero (which the sparse layout
//! requires of the background: it refuses a grid whose background is not zero density). A
//! constant brick is an instance of a grid of ones whose density scale is the value, which
//! the renderers apply before the curve: the same again.
//!
//! **What differs.** The fields are the same; the discretisations of the renderers follow the
//! volumes, so images agree to their discretisation error rather than to rounding:
//!
//! - the light pass's shadow-buffer texels are laid from the light-space footprint of the
//!   volumes' boxes, which the bricks change (3·10⁻⁴ relL2 on `assets/smoke-vdb.ron`'s low
//!   sun; 3·10⁻⁶ with a light along a grid axis, whose footprint they keep);
//! - the view pass keeps the generation order (volumes, then cells) for splats of equal depth,
//!   so a camera looking along a grid axis, whose cells of one slice share a depth, blends
//!   them in another order;
//! - the reference cuts its eye-ray steps at every volume's entry and exit, so its midpoint
//!   samples move (its O(h²) quadrature error; the shadow integral is exact either way);
//! - level of detail works per instance: each brick picks its own level and its mip chain
//!   stops at one cell per brick (8³ → 1³ in three levels), where the dense grid's chain goes
//!   on coarser; both are the method's level-of-detail approximation;
//! - Phong normals from `−∇ρ` (central differences of one volume's field) see zero beyond a
//!   brick's face, so they differ in the cells at brick faces.
//!
//! [`Layout::Auto`] keeps the dense layout where it costs little: when the active box has at
//! most [`AUTO_DENSE_CELLS`] (2²⁴) cells, when at least half of it lies in blocks that a leaf
//! or non-zero tile touches, or when the background is not zero density; otherwise, and
//! whenever the box exceeds [`LoadOptions::max_cells`], it goes sparse.
//!
//! # Memory and reading
//!
//! The file is read only if it is a regular file. A `.vdb` file is read in pieces: the header
//! and each grid descriptor, whose offsets are checked against the file's length before the
//! next is sought (the next descriptor follows the previous grid's data), then only the byte
//! range of each grid asked for (at most 8 GiB). A `.nvdb` file's header and grid count are
//! checked against its length before the file (at most 8 GiB) is read. Every size inside a
//! grid is checked against the bytes present before anything is allocated from it; errors
//! name the file, the byte offset and what was expected there.
//!
//! The dense layout must have at most [`LoadOptions::max_cells`] cells (2²⁷ by default). The
//! sparse layout is limited instead by its bricks ([`LoadOptions::max_bricks`], 2²⁰) and the
//! cells they store ([`LoadOptions::max_brick_cells`], 2²⁷): its cost follows the active
//! leaves, not the box.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use glam::{DVec3, IVec3, UVec3};
use thiserror::Error;

use super::{codec, input, nanovdb};

/// A `.vdb` or `.nvdb` file that cannot be read as a density grid; every variant names the
/// file.
#[derive(Debug, Error)]
pub enum VdbError {
    /// The file could not be opened or read (or is not a regular file).
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The bytes do not follow the format.
    #[error("{path}: byte {offset}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// Byte offset of the problem (in the decompressed grid for compressed `.nvdb` files).
        offset: u64,
        /// Where (grid, node) and what was found and expected.
        reason: String,
    },
    /// The file is valid but holds something kasumi does not read as density.
    #[error("{path}: {what}; {fix}")]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What the file holds.
        what: String,
        /// What to do about it.
        fix: String,
    },
    /// The requested grid is not in the file.
    #[error("{path}: {problem}; the file holds {available}")]
    NoGrid {
        /// The file.
        path: PathBuf,
        /// What was asked for.
        problem: String,
        /// The grids in the file, with their types.
        available: String,
    },
}

/// What a grid's values mean (OpenVDB's `class` metadata, NanoVDB's `GridClass`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum GridClass {
    /// A fog volume: density in `[0, 1]`, zero background.
    FogVolume,
    /// A narrow-band signed distance field (negative inside).
    LevelSet,
    /// The file says nothing (read as density).
    Unknown,
    /// Anything else, by name.
    Other(String),
}

/// Index to world: `world = scale ⊙ index + translation` (axis-aligned maps only).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IndexMap {
    /// World size of a voxel along each axis (> 0).
    pub scale: DVec3,
    /// World position of index `(0, 0, 0)`.
    pub translation: DVec3,
}

impl IndexMap {
    /// World position of the index-space point `p`.
    #[must_use]
    pub fn to_world(&self, p: DVec3) -> DVec3 {
        self.scale * p + self.translation
    }
}

/// One 8³ leaf: its origin (a multiple of 8), active mask and all 512 values, `z` fastest
/// (OpenVDB's order: `offset = (x · 8 + y) · 8 + z`).
#[derive(Clone, Debug, PartialEq)]
pub struct Leaf {
    /// Index of the leaf's first voxel.
    pub origin: IVec3,
    /// Bit `n` of word `n / 64` is voxel `n`'s active state.
    pub active: [u64; 8],
    /// The 512 values.
    pub values: Vec<f32>,
}

/// A block of `size³` voxels stored as one value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tile {
    /// Index of the block's first voxel.
    pub origin: IVec3,
    /// Edge length in voxels (8, 128 or 4096).
    pub size: u32,
    /// The value of every voxel of the block.
    pub value: f32,
    /// Whether the block's voxels are active.
    pub active: bool,
}

/// A grid as the file stores it: leaves and tiles (only tiles that are active or differ from
/// the background are kept).
#[derive(Clone, Debug, PartialEq)]
pub struct SparseGrid {
    /// The grid's name (may be empty in `.nvdb` files).
    pub name: String,
    /// What the values mean.
    pub class: GridClass,
    /// The value of every voxel the tree does not store.
    pub background: f32,
    /// Index to world.
    pub map: IndexMap,
    /// The leaves, in file order.
    pub leaves: Vec<Leaf>,
    /// The tiles.
    pub tiles: Vec<Tile>,
}

fn leaf_offset_to_local(n: usize) -> IVec3 {
    IVec3::new((n >> 6) as i32, ((n >> 3) & 7) as i32, (n & 7) as i32)
}

fn bit(mask: &[u64], n: usize) -> bool {
    mask[n >> 6] >> (n & 63) & 1 == 1
}

impl SparseGrid {
    /// Active voxels: leaf voxels whose bit is on plus every voxel of active tiles.
    #[must_use]
    pub fn active_voxel_count(&self) -> u64 {
        let leaves: u64 =
            self.leaves.iter().map(|l| l.active.iter().map(|w| u64::from(w.count_ones())).sum::<u64>()).sum();
        let tiles: u64 = self.tiles.iter().filter(|t| t.active).map(|t| u64::from(t.size).pow(3)).sum();
        leaves + tiles
    }

    /// Inclusive index box of the active voxels, `None` when there are none.
    #[must_use]
    pub fn active_bbox(&self) -> Option<(IVec3, IVec3)> {
        let mut lo = IVec3::MAX;
        let mut hi = IVec3::MIN;
        for l in &self.leaves {
            for (w, &word) in l.active.iter().enumerate() {
                let mut bits = word;
                while bits != 0 {
                    let n = w * 64 + bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    let p = l.origin + leaf_offset_to_local(n);
                    lo = lo.min(p);
                    hi = hi.max(p);
                }
            }
        }
        for t in self.tiles.iter().filter(|t| t.active) {
            lo = lo.min(t.origin);
            // Origins are checked to leave room for the whole block in i32.
            hi = hi.max(t.origin + IVec3::splat(t.size as i32 - 1));
        }
        (lo.cmple(hi).all()).then_some((lo, hi))
    }

    /// The tree's values over the index box starting at `min` with `dims` voxels, `x` fastest.
    /// The caller bounds `dims` (the result has `dims.x · dims.y · dims.z` values).
    #[must_use]
    pub fn sample_box(&self, min: IVec3, dims: UVec3) -> Vec<f32> {
        let n = dims.as_u64vec3().element_product() as usize;
        let mut out = vec![self.background; n];
        let max = min.as_i64vec3() + dims.as_i64vec3() - 1;
        let min = min.as_i64vec3();
        let at = |p: glam::I64Vec3| {
            let q = (p - min).as_u64vec3();
            ((q.z * u64::from(dims.y) + q.y) * u64::from(dims.x) + q.x) as usize
        };
        for t in &self.tiles {
            let lo = t.origin.as_i64vec3().max(min);
            let hi = (t.origin.as_i64vec3() + i64::from(t.size) - 1).min(max);
            if lo.cmpgt(hi).any() {
                continue;
            }
            for z in lo.z..=hi.z {
                for y in lo.y..=hi.y {
                    let row = at(glam::I64Vec3::new(lo.x, y, z));
                    out[row..row + (hi.x - lo.x + 1) as usize].fill(t.value);
                }
            }
        }
        for l in &self.leaves {
            let o = l.origin.as_i64vec3();
            if (o + 7).cmplt(min).any() || o.cmpgt(max).any() {
                continue;
            }
            for (n, &v) in l.values.iter().enumerate() {
                let p = o + leaf_offset_to_local(n).as_i64vec3();
                if p.cmpge(min).all() && p.cmple(max).all() {
                    out[at(p)] = v;
                }
            }
        }
        out
    }
}

/// How a grid's cells become kasumi grids ([`load`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Layout {
    /// Dense when the active box is small ([`AUTO_DENSE_CELLS`]) or at least half covered by
    /// the grid's 8³ blocks, sparse otherwise (module docs, "Layouts").
    #[default]
    Auto,
    /// One grid over the active box (at most [`LoadOptions::max_cells`] cells).
    Dense,
    /// One brick per 8³ block that holds anything ([`Bricks`]).
    Sparse,
}

/// How [`load_density`] and [`load`] turn a grid into density.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadOptions {
    /// Convert a level set to fog: `density = clamp(−sdf / width, 0, 1)`, so density is 1 from
    /// `width` inside the surface inwards and 0 outside it.
    pub fog_from_level_set: bool,
    /// The `width` of that ramp in world units; `None` takes the level set's background
    /// value, its narrow-band half-width (usually 3 voxels).
    pub level_set_width: Option<f32>,
    /// Most cells the active box may have in the dense layout (4 bytes per cell).
    pub max_cells: u64,
    /// Dense, sparse, or chosen by the grid ([`load`] only; [`load_density`] is dense).
    pub layout: Layout,
    /// Most bricks the sparse layout builds.
    pub max_bricks: usize,
    /// Most cells the sparse layout's bricks may hold in all (constant bricks hold none).
    pub max_brick_cells: u64,
}

/// Default [`LoadOptions::max_cells`]: 2²⁷ (512³) cells, 512 MiB of density.
pub const DEFAULT_MAX_CELLS: u64 = 1 << 27;

/// Default [`LoadOptions::max_bricks`]: 2²⁰ bricks (a scene volume each).
pub const DEFAULT_MAX_BRICKS: usize = 1 << 20;

/// Default [`LoadOptions::max_brick_cells`]: 2²⁷ cells, 512 MiB of density in bricks.
pub const DEFAULT_MAX_BRICK_CELLS: u64 = 1 << 27;

/// [`Layout::Auto`] keeps active boxes of at most this many cells (2²⁴, 64 MiB) dense.
pub const AUTO_DENSE_CELLS: u64 = 1 << 24;

/// Edge of a brick in voxels: an OpenVDB leaf.
pub const BRICK: i32 = 8;

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            fog_from_level_set: false,
            level_set_width: None,
            max_cells: DEFAULT_MAX_CELLS,
            layout: Layout::Auto,
            max_bricks: DEFAULT_MAX_BRICKS,
            max_brick_cells: DEFAULT_MAX_BRICK_CELLS,
        }
    }
}

/// A grid made dense over its active box, ready for [`crate::scene::Grid::try_new`].
#[derive(Clone, Debug, PartialEq)]
pub struct Density {
    /// The grid's name in the file.
    pub name: String,
    /// What the file said the values are.
    pub class: GridClass,
    /// Index of cell `(0, 0, 0)`: the active box's lower corner.
    pub index_min: IVec3,
    /// Cells along x, y, z.
    pub dims: UVec3,
    /// Density per cell, `x` fastest: `density[(z·ny + y)·nx + x]`.
    pub density: Vec<f32>,
    /// The second grid asked for ([`load_density`]'s `temperature`), over the same cells.
    pub temperature: Option<Vec<f32>>,
    /// Active voxels of the density grid in the file.
    pub active_voxels: u64,
    /// Index to world.
    pub map: IndexMap,
    /// World position of the unit cube's corner `u = 0` (index `index_min − ½`).
    pub world_min: DVec3,
    /// World position of the corner `u = 1` (index `index_min + dims − ½`).
    pub world_max: DVec3,
}

/// The two formats, told apart by their first bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// OpenVDB: the 64-bit magic number `0x56444220` (" BDV").
    OpenVdb,
    /// NanoVDB: the bytes `NanoVDB0`.
    NanoVdb,
}

/// OpenVDB's magic number, stored as a little-endian 64-bit integer.
const VDB_MAGIC: u64 = 0x5644_4220;
/// Most bytes read into memory at once: a whole `.nvdb` file, or one grid of a `.vdb` file.
const MAX_FILE: u64 = 8 << 30;
/// Longest name read from a `.vdb` file's header (grid, type and metadata names).
const MAX_NAME: u64 = 1 << 16;
/// Most leaves a grid may have (2²¹ leaves are 2³⁰ voxels, 4 GiB of values).
pub(crate) const MAX_LEAVES: usize = 1 << 21;

/// Tells the format from the first bytes of a file.
#[must_use]
pub fn detect(head: &[u8]) -> Option<Format> {
    if head.len() >= 8 && u64::from_le_bytes(head[..8].try_into().ok()?) == VDB_MAGIC {
        Some(Format::OpenVdb)
    } else if head.starts_with(b"NanoVDB") {
        Some(Format::NanoVdb)
    } else {
        None
    }
}

/// A name and a one-line description of a grid in a file, for "no such grid" messages.
pub(crate) struct GridListing {
    pub(crate) name: String,
    pub(crate) kind: String,
}

/// Picks the grid asked for. `None` asks for the only grid. With `lenient`, a file whose only
/// grid has no name (NanoVDB converters often drop it) serves any name.
pub(crate) fn choose(
    path: &Path,
    grids: &[GridListing],
    wanted: Option<&str>,
    lenient: bool,
) -> Result<usize, VdbError> {
    let listing = || {
        if grids.is_empty() {
            "no grids".to_owned()
        } else {
            grids.iter().map(|g| format!("{:?} ({})", g.name, g.kind)).collect::<Vec<_>>().join(", ")
        }
    };
    match wanted {
        Some(w) => {
            if let Some(i) = grids.iter().position(|g| g.name == w) {
                Ok(i)
            } else if lenient && grids.len() == 1 && grids[0].name.is_empty() {
                Ok(0)
            } else {
                Err(VdbError::NoGrid {
                    path: path.to_owned(),
                    problem: format!("no grid named {w:?}"),
                    available: listing(),
                })
            }
        }
        None if grids.len() == 1 => Ok(0),
        None => Err(VdbError::NoGrid {
            path: path.to_owned(),
            problem: format!("{} grids and none named: give `grid: \"…\"`", grids.len()),
            available: listing(),
        }),
    }
}

/// Reads the grids `names` (each `None` = the only grid) from a `.vdb` or `.nvdb` file. The
/// first name is also served by a file's only grid when that grid has no name.
///
/// A `.vdb` file is read piece by piece: the header and every grid descriptor first, each
/// size and offset checked against the file's length before anything is allocated from it,
/// then only the byte ranges of the grids asked for. A `.nvdb` file's header is checked the
/// same way before the file is read whole.
pub fn read_grids(path: &Path, names: &[Option<&str>]) -> Result<Vec<SparseGrid>, VdbError> {
    let io = |source: std::io::Error| VdbError::Io { path: path.to_owned(), source };
    let (mut file, len) = input::open_regular(path, ".vdb or .nvdb").map_err(io)?;
    // The format is checked from the first bytes before the rest is read.
    let head = input::read_exactly(&mut file, len.min(64)).map_err(io)?;
    let format = detect(&head).ok_or_else(|| VdbError::Format {
        path: path.to_owned(),
        offset: 0,
        reason: format!(
            "starts with {:02x?}, which is neither an OpenVDB file (magic 0x56444220) nor a NanoVDB file \
             (\"NanoVDB0\")",
            &head[..head.len().min(8)]
        ),
    })?;
    match format {
        Format::OpenVdb => {
            // The cursor reads from the start; the first bytes were only looked at.
            std::io::Seek::rewind(&mut file).map_err(io)?;
            let mut cur = FileCursor::new(file, len, path);
            let file = VdbFile::parse(&mut cur)?;
            names.iter().enumerate().map(|(i, n)| file.read_grid(&mut cur, file.choose(*n, i == 0)?)).collect()
        }
        Format::NanoVdb => {
            nanovdb::check_header(&head, len, path)?;
            if len > MAX_FILE {
                return Err(too_large(path, len));
            }
            let mut bytes = head;
            bytes.extend(input::read_exactly(&mut file, len - bytes.len() as u64).map_err(io)?);
            let file = nanovdb::NanoFile::parse(&bytes, path)?;
            names.iter().enumerate().map(|(i, n)| file.read_grid(choose(path, &file.listing(), *n, i == 0)?)).collect()
        }
    }
}

fn too_large(path: &Path, len: u64) -> VdbError {
    VdbError::Unsupported {
        path: path.to_owned(),
        what: format!("{len} bytes to read at once, more than the {MAX_FILE} kasumi reads"),
        fix: "split the file or lower the grid's resolution".to_owned(),
    }
}

/// Reads grid `grid` (`None`: the only grid) of a `.vdb` or `.nvdb` file as density over its
/// active box, with `temperature` (a second grid of the same file, sampled on the same cells)
/// if asked for. Fails with a message naming the file for anything that is not a density
/// field (level sets unless converted, points, vectors) and for boxes larger than
/// `options.max_cells`. Always dense, whatever `options.layout` says ([`load`] honours it).
pub fn load_density(
    path: &Path,
    grid: Option<&str>,
    temperature: Option<&str>,
    options: &LoadOptions,
) -> Result<Density, VdbError> {
    Prepared::read(path, grid, temperature, options)?.dense(options)
}

/// One block of a [`Bricks`] grid: the cells `offset .. offset + dims` of the active box.
#[derive(Clone, Debug, PartialEq)]
pub struct Brick {
    /// First cell of the brick, counted from the active box's corner
    /// ([`Bricks::index_min`]).
    pub offset: UVec3,
    /// Cells along x, y, z (8 each, fewer where the block is cut by the active box).
    pub dims: UVec3,
    /// The brick's density.
    pub values: BrickValues,
    /// Temperatures over the same cells, `x` fastest, when [`load`] was asked for them.
    pub temperature: Option<Vec<f32>>,
}

/// A brick's density.
#[derive(Clone, Debug, PartialEq)]
pub enum BrickValues {
    /// One value per cell, `x` fastest.
    Cells(Vec<f32>),
    /// The same value (> 0) in every cell: a tile, or a leaf of equal values. Only bricks
    /// without temperatures are constant.
    Constant(f32),
}

/// A grid kept sparse: the active box of [`Density`], of which only the 8³ blocks that hold
/// a non-zero value are stored.
#[derive(Clone, Debug, PartialEq)]
pub struct Bricks {
    /// The grid's name in the file.
    pub name: String,
    /// What the file said the values are.
    pub class: GridClass,
    /// Index of the active box's first cell (as [`Density::index_min`]).
    pub index_min: IVec3,
    /// Cells of the active box along x, y, z (as [`Density::dims`]).
    pub dims: UVec3,
    /// The blocks, in increasing `(z, y, x)` order of their origins.
    pub bricks: Vec<Brick>,
    /// Active voxels of the density grid in the file.
    pub active_voxels: u64,
    /// Index to world.
    pub map: IndexMap,
    /// World position of the active box's corner `u = 0` (as [`Density::world_min`]).
    pub world_min: DVec3,
    /// World position of its corner `u = 1` (as [`Density::world_max`]).
    pub world_max: DVec3,
}

impl Bricks {
    /// Cells the bricks store (constant bricks store none): what their values cost, four bytes
    /// each (twice with temperatures).
    #[must_use]
    pub fn stored_cells(&self) -> u64 {
        self.bricks
            .iter()
            .map(|b| match b.values {
                BrickValues::Cells(ref v) => v.len() as u64,
                BrickValues::Constant(_) => 0,
            })
            .sum()
    }
}

/// A grid read by [`load`], in the layout chosen.
#[derive(Clone, Debug, PartialEq)]
pub enum Loaded {
    /// One grid over the active box.
    Dense(Density),
    /// Its non-empty 8³ blocks.
    Sparse(Bricks),
}

/// [`load_density`] in the layout `options.layout` asks for: [`Layout::Dense`] as
/// [`load_density`], [`Layout::Sparse`] as [`Bricks`], [`Layout::Auto`] by the rule of the
/// module docs ("Layouts"). The sparse layout needs a grid whose background is zero density
/// (a fog volume's 0, a level set's outside); it fails for others, which `Auto` keeps dense.
pub fn load(
    path: &Path,
    grid: Option<&str>,
    temperature: Option<&str>,
    options: &LoadOptions,
) -> Result<Loaded, VdbError> {
    let p = Prepared::read(path, grid, temperature, options)?;
    let sparse = match options.layout {
        Layout::Dense => false,
        Layout::Sparse => true,
        Layout::Auto => {
            // In this order, so that small boxes never count their blocks.
            let cells = p.box_cells();
            p.density_of(p.grid.background) == 0.0
                && cells > AUTO_DENSE_CELLS
                && (cells > options.max_cells || cells / 2 > p.tile_blocks().1.saturating_mul(512))
        }
    };
    if sparse { p.sparse(options).map(Loaded::Sparse) } else { p.dense(options).map(Loaded::Dense) }
}

/// A density grid read and checked, with its active box, before it is laid out.
struct Prepared<'a> {
    path: &'a Path,
    grid: SparseGrid,
    temperature: Option<SparseGrid>,
    index_min: IVec3,
    index_max: IVec3,
    /// The level-set ramp width when the grid is converted to fog.
    ramp: Option<f32>,
}

impl<'a> Prepared<'a> {
    fn read(
        path: &'a Path,
        grid: Option<&str>,
        temperature: Option<&str>,
        options: &LoadOptions,
    ) -> Result<Self, VdbError> {
        let mut names = vec![grid];
        names.extend(temperature.map(Some));
        let mut grids = read_grids(path, &names)?.into_iter();
        let Some(g) = grids.next() else {
            return Err(VdbError::NoGrid {
                path: path.to_owned(),
                problem: "no grid read".to_owned(),
                available: String::new(),
            });
        };
        let unsupported =
            |what: String, fix: &str| VdbError::Unsupported { path: path.to_owned(), what, fix: fix.to_owned() };
        let level_set = g.class == GridClass::LevelSet;
        if level_set && !options.fog_from_level_set {
            return Err(unsupported(
                format!("grid {:?} is a level set (a signed distance field, negative inside), not a density", g.name),
                "convert it to a fog volume (OpenVDB's `vdb_tool -l2f` or Houdini's VDB Convert to fog), or set \
                 `fog_from_level_set: true` on the grid source to convert it while loading",
            ));
        }
        let ramp = if level_set {
            let width = options.level_set_width.unwrap_or(g.background);
            if !(width.is_finite() && width > 0.0) {
                return Err(unsupported(
                    format!(
                        "the level set's ramp width {width} (its background value unless `level_set_width` is given)"
                    ),
                    "give `level_set_width` > 0 in world units",
                ));
            }
            Some(width)
        } else {
            None
        };
        let (index_min, index_max) = g.active_bbox().ok_or_else(|| {
            unsupported(format!("grid {:?} has no active voxels", g.name), "name a grid that holds data")
        })?;
        let temperature = grids.next();
        if let Some(t) = &temperature
            && t.map != g.map
        {
            return Err(unsupported(
                format!("temperature grid {:?} has another transform than density grid {:?}", t.name, g.name),
                "resample the temperature grid onto the density grid's transform",
            ));
        }
        Ok(Self { path, grid: g, temperature, index_min, index_max, ramp })
    }

    fn unsupported(&self, what: String, fix: &str) -> VdbError {
        VdbError::Unsupported { path: self.path.to_owned(), what, fix: fix.to_owned() }
    }

    /// The density a stored value stands for (the level-set ramp, or the value itself).
    fn density_of(&self, v: f32) -> f32 {
        match self.ramp {
            Some(width) => (-v / width).clamp(0.0, 1.0),
            None => v,
        }
    }

    fn box_dims(&self) -> glam::U64Vec3 {
        (self.index_max.as_i64vec3() - self.index_min.as_i64vec3() + 1).as_u64vec3()
    }

    fn box_cells(&self) -> u64 {
        let d = self.box_dims();
        d.x.saturating_mul(d.y).saturating_mul(d.z)
    }

    fn world_box(&self) -> (DVec3, DVec3) {
        let map = self.grid.map;
        (map.to_world(self.index_min.as_dvec3() - 0.5), map.to_world(self.index_max.as_dvec3() + 0.5))
    }

    /// The density grid's stored values over `dims` voxels from `min`, `x` fastest, as
    /// density (finite, ≥ 0), and the temperature grid's values there (kelvin ≥ 0); errors
    /// name the voxel.
    fn checked(
        &self,
        min: IVec3,
        dims: UVec3,
        stored: Vec<f32>,
        temperature: Option<Vec<f32>>,
    ) -> Result<(Vec<f32>, Option<Vec<f32>>), VdbError> {
        let voxel = |i: usize| {
            let (nx, ny) = (dims.x as usize, dims.y as usize);
            min + IVec3::new((i % nx) as i32, ((i / nx) % ny) as i32, (i / (nx * ny)) as i32)
        };
        let mut density = stored;
        if self.ramp.is_some() {
            for v in &mut density {
                *v = self.density_of(*v);
            }
        }
        if let Some(i) = density.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(self.unsupported(
                format!(
                    "grid {:?}: voxel {} holds {}, but density must be finite and ≥ 0",
                    self.grid.name,
                    voxel(i),
                    density[i]
                ),
                "clamp the grid to ≥ 0 (e.g. with a VDB Activate/Clip or a volume wrangle) before loading it",
            ));
        }
        let temperature = match (&self.temperature, temperature) {
            (Some(t), Some(values)) => {
                if let Some(i) = values.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
                    return Err(self.unsupported(
                        format!(
                            "temperature grid {:?}: voxel {} holds {}, not a kelvin value ≥ 0",
                            t.name,
                            voxel(i),
                            values[i]
                        ),
                        "store temperatures in kelvin",
                    ));
                }
                Some(values)
            }
            _ => None,
        };
        Ok((density, temperature))
    }

    fn dense(self, options: &LoadOptions) -> Result<Density, VdbError> {
        let (index_min, index_max) = (self.index_min, self.index_max);
        let dims64 = self.box_dims();
        let cells = dims64.x.checked_mul(dims64.y).and_then(|n| n.checked_mul(dims64.z));
        let dims = match cells {
            Some(n) if n <= options.max_cells && dims64.max_element() <= u64::from(u32::MAX) => dims64.as_uvec3(),
            _ => {
                return Err(self.unsupported(
                    format!(
                        "grid {:?}'s active box {}×{}×{} (index {index_min} to {index_max}) has more than the {} \
                         cells kasumi makes dense",
                        self.grid.name, dims64.x, dims64.y, dims64.z, options.max_cells
                    ),
                    "give `layout: Sparse` on the grid source to keep only its 8³ blocks, or crop or resample the \
                     grid to a smaller box",
                ));
            }
        };
        let stored = self.grid.sample_box(index_min, dims);
        let temperature = self.temperature.as_ref().map(|t| t.sample_box(index_min, dims));
        let (density, temperature) = self.checked(index_min, dims, stored, temperature)?;
        let (world_min, world_max) = self.world_box();
        Ok(Density {
            name: self.grid.name.clone(),
            class: self.grid.class.clone(),
            index_min,
            dims,
            density,
            temperature,
            active_voxels: self.grid.active_voxel_count(),
            map: self.grid.map,
            world_min,
            world_max,
        })
    }

    /// The 8³-aligned block range (first and last origin) of each tile with non-zero density
    /// inside the active box, and how many blocks the leaves and those tiles touch (an upper
    /// bound: a leaf inside a tile counts twice).
    fn tile_blocks(&self) -> (Vec<(IVec3, IVec3)>, u64) {
        let (lo, hi) = (self.index_min, self.index_max);
        let align = |p: IVec3| p & IVec3::splat(!(BRICK - 1));
        let mut count = self.leaves_in_box().count() as u64;
        let mut tiles = Vec::new();
        for t in &self.grid.tiles {
            let (a, b) = (t.origin.max(lo), (t.origin + IVec3::splat(t.size as i32 - 1)).min(hi));
            if a.cmpgt(b).any() || self.density_of(t.value) == 0.0 {
                continue;
            }
            let (a, b) = (align(a), align(b));
            let n = ((b - a) / BRICK + 1).as_u64vec3();
            count = count.saturating_add(n.x * n.y * n.z);
            tiles.push((a, b));
        }
        (tiles, count)
    }

    fn leaves_in_box(&self) -> impl Iterator<Item = &Leaf> {
        let (lo, hi) = (self.index_min, self.index_max);
        self.grid.leaves.iter().filter(move |l| l.origin.cmple(hi).all() && (l.origin + (BRICK - 1)).cmpge(lo).all())
    }

    /// Origins of the 8³ blocks inside the active box that a leaf or a non-zero tile touches,
    /// sorted by `(z, y, x)`; more than `max` of them is an error, found before any is listed.
    fn candidate_blocks(&self, max: u64) -> Result<Vec<IVec3>, VdbError> {
        let (tiles, count) = self.tile_blocks();
        if count > max {
            return Err(self.too_many_bricks(count, max));
        }
        let mut blocks: Vec<IVec3> = self.leaves_in_box().map(|l| l.origin & IVec3::splat(!(BRICK - 1))).collect();
        for (a, b) in tiles {
            for z in (a.z..=b.z).step_by(BRICK as usize) {
                for y in (a.y..=b.y).step_by(BRICK as usize) {
                    for x in (a.x..=b.x).step_by(BRICK as usize) {
                        blocks.push(IVec3::new(x, y, z));
                    }
                }
            }
        }
        blocks.sort_unstable_by_key(|p| (p.z, p.y, p.x));
        blocks.dedup();
        Ok(blocks)
    }

    fn too_many_bricks(&self, count: u64, max: u64) -> VdbError {
        self.unsupported(
            format!(
                "grid {:?} needs {count} bricks of 8³ voxels (its leaves and non-zero tiles inside the active box \
                 {} to {}), more than the {max} kasumi builds",
                self.grid.name, self.index_min, self.index_max
            ),
            "crop the grid to the region the scene shows, or resample it coarser",
        )
    }

    fn sparse(self, options: &LoadOptions) -> Result<Bricks, VdbError> {
        let background = self.density_of(self.grid.background);
        if background != 0.0 {
            return Err(self.unsupported(
                format!(
                    "grid {:?} has background density {background}, which the sparse layout cannot leave out",
                    self.grid.name
                ),
                "give `layout: Dense` on the grid source (or let `Auto` choose it)",
            ));
        }
        let blocks = self.candidate_blocks(options.max_bricks as u64)?;
        let density = BlockIndex::new(&self.grid);
        let temperature = self.temperature.as_ref().map(BlockIndex::new);
        let mut bricks = Vec::new();
        let mut stored = 0u64;
        for block in blocks {
            let min = block.max(self.index_min);
            let dims = ((block + (BRICK - 1)).min(self.index_max) - min + 1).as_uvec3();
            let raw = density.block(block, min, dims);
            let t = temperature.as_ref().map(|t| t.block(block, min, dims));
            let (values, temperatures) = self.checked(min, dims, raw, t)?;
            if values.iter().all(|&v| v == 0.0) {
                continue;
            }
            let values = match values.first() {
                Some(&v) if temperatures.is_none() && values.iter().all(|&w| w == v) => BrickValues::Constant(v),
                _ => {
                    stored += values.len() as u64;
                    BrickValues::Cells(values)
                }
            };
            if stored > options.max_brick_cells {
                return Err(self.unsupported(
                    format!(
                        "grid {:?}'s bricks hold more than the {} cells kasumi keeps (8³ blocks inside the active box \
                         {} to {})",
                        self.grid.name, options.max_brick_cells, self.index_min, self.index_max
                    ),
                    "crop the grid to the region the scene shows, or resample it coarser",
                ));
            }
            bricks.push(Brick { offset: (min - self.index_min).as_uvec3(), dims, values, temperature: temperatures });
        }
        let (world_min, world_max) = self.world_box();
        Ok(Bricks {
            name: self.grid.name.clone(),
            class: self.grid.class.clone(),
            index_min: self.index_min,
            dims: self.box_dims().as_uvec3(),
            bricks,
            active_voxels: self.grid.active_voxel_count(),
            map: self.grid.map,
            world_min,
            world_max,
        })
    }
}

/// Leaves and tiles of a grid by origin, to read one 8³ block at a time.
struct BlockIndex<'g> {
    grid: &'g SparseGrid,
    leaves: std::collections::HashMap<IVec3, usize>,
    tiles: std::collections::HashMap<(IVec3, u32), f32>,
}

impl<'g> BlockIndex<'g> {
    fn new(grid: &'g SparseGrid) -> Self {
        // Later entries win, as in [`SparseGrid::sample_box`], which writes them in order.
        let leaves = grid.leaves.iter().enumerate().map(|(i, l)| (l.origin, i)).collect();
        let tiles = grid.tiles.iter().map(|t| ((t.origin, t.size), t.value)).collect();
        Self { grid, leaves, tiles }
    }

    /// The values of `g` over `dims` voxels from `min`, inside the 8³ block at `block`, `x`
    /// fastest: the leaf's values if the block is a leaf, else the tile holding it, else the
    /// background.
    fn block(&self, block: IVec3, min: IVec3, dims: UVec3) -> Vec<f32> {
        let g = self.grid;
        let n = dims.as_u64vec3().element_product() as usize;
        let Some(leaf) = self.leaves.get(&block).and_then(|&i| g.leaves.get(i)) else {
            let tile = [8u32, 128, 4096].iter().find_map(|&size| {
                let origin = block & IVec3::splat(!(size as i32 - 1));
                self.tiles.get(&(origin, size)).copied()
            });
            return vec![tile.unwrap_or(g.background); n];
        };
        let mut out = Vec::with_capacity(n);
        let local = min - block;
        for z in 0..dims.z as i32 {
            for y in 0..dims.y as i32 {
                for x in 0..dims.x as i32 {
                    let p = local + IVec3::new(x, y, z);
                    let v = leaf.values.get(((p.x * 8 + p.y) * 8 + p.z) as usize).copied();
                    out.push(v.unwrap_or(g.background));
                }
            }
        }
        out
    }
}

// ---------------------------------------------------------------------------------------
// Byte reading with offsets in errors.

/// Reads little-endian values from a byte slice; every error names the file, the offset and
/// the current context (grid, node).
pub(crate) struct Cursor<'a> {
    pub(crate) bytes: &'a [u8],
    pub(crate) pos: usize,
    pub(crate) path: &'a Path,
    pub(crate) context: String,
    /// Added to offsets in messages (the position of a decompressed buffer in the file is not
    /// meaningful, so this is 0 there and the context says so).
    pub(crate) base: u64,
}

impl<'a> Cursor<'a> {
    pub(crate) fn new(bytes: &'a [u8], path: &'a Path) -> Self {
        Self { bytes, pos: 0, path, context: String::new(), base: 0 }
    }

    pub(crate) fn err(&self, at: usize, reason: impl Into<String>) -> VdbError {
        let reason = reason.into();
        VdbError::Format {
            path: self.path.to_owned(),
            offset: self.base + at as u64,
            reason: if self.context.is_empty() { reason } else { format!("{}: {reason}", self.context) },
        }
    }

    pub(crate) fn remaining(&self) -> usize {
        self.bytes.len().saturating_sub(self.pos)
    }

    pub(crate) fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], VdbError> {
        if n > self.remaining() {
            return Err(self.err(
                self.pos,
                format!("{what} needs {n} bytes, but only {} are left (is the file truncated?)", self.remaining()),
            ));
        }
        let s = self.bytes.get(self.pos..self.pos + n).unwrap_or_default();
        self.pos += n;
        Ok(s)
    }

    pub(crate) fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], VdbError> {
        let s = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    pub(crate) fn u8(&mut self, what: &str) -> Result<u8, VdbError> {
        Ok(self.array::<1>(what)?[0])
    }
    pub(crate) fn u32(&mut self, what: &str) -> Result<u32, VdbError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn i32(&mut self, what: &str) -> Result<i32, VdbError> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn u64(&mut self, what: &str) -> Result<u64, VdbError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn i64(&mut self, what: &str) -> Result<i64, VdbError> {
        Ok(i64::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn f32(&mut self, what: &str) -> Result<f32, VdbError> {
        Ok(f32::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn f64(&mut self, what: &str) -> Result<f64, VdbError> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn dvec3(&mut self, what: &str) -> Result<DVec3, VdbError> {
        Ok(DVec3::new(self.f64(what)?, self.f64(what)?, self.f64(what)?))
    }
    pub(crate) fn ivec3(&mut self, what: &str) -> Result<IVec3, VdbError> {
        Ok(IVec3::new(self.i32(what)?, self.i32(what)?, self.i32(what)?))
    }
    /// A `u32` length and that many bytes, as text.
    fn string(&mut self, what: &str) -> Result<String, VdbError> {
        let at = self.pos;
        let n = self.u32(what)? as usize;
        if n > self.remaining() {
            self.pos = at;
            return Err(self.err(at, format!("{what} is {n} bytes long, but only {} are left", self.remaining())));
        }
        Ok(String::from_utf8_lossy(self.take(n, what)?).into_owned())
    }
    fn mask(&mut self, words: usize, what: &str) -> Result<Vec<u64>, VdbError> {
        let s = self.take(8 * words, what)?;
        Ok(s.chunks_exact(8).map(|c| u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]])).collect())
    }
}

/// IEEE 754 binary16 to f32 (exact).
pub(crate) fn f16_to_f32(h: u16) -> f32 {
    let sign = u32::from(h >> 15) << 31;
    let exp = u32::from((h >> 10) & 0x1f);
    let man = u32::from(h & 0x3ff);
    match exp {
        0 => {
            // Zero or subnormal: man · 2⁻²⁴.
            let v = man as f32 * (1.0 / 16_777_216.0);
            if sign != 0 { -v } else { v }
        }
        31 => f32::from_bits(sign | 0x7f80_0000 | (man << 13)),
        _ => f32::from_bits(sign | ((exp + 112) << 23) | (man << 13)),
    }
}

// ---------------------------------------------------------------------------------------
// OpenVDB.

/// Grid compression flags (OpenVDB `io/Compression.h`).
const COMPRESS_ZIP: u32 = 0x1;
const COMPRESS_ACTIVE_MASK: u32 = 0x2;
const COMPRESS_BLOSC: u32 = 0x4;

/// Per-node flags saying which inactive values are stored (`io/Compression.h`).
const NO_MASK_OR_INACTIVE_VALS: u8 = 0;
const NO_MASK_AND_ONE_INACTIVE_VAL: u8 = 2;
const MASK_AND_NO_INACTIVE_VALS: u8 = 3;
const MASK_AND_ONE_INACTIVE_VAL: u8 = 4;
const MASK_AND_TWO_INACTIVE_VALS: u8 = 5;
const NO_MASK_AND_ALL_VALS: u8 = 6;

/// A grid descriptor from the file header.
struct Descriptor {
    name: String,
    type_name: String,
    half: bool,
    instance_parent: String,
    /// File offset of the grid's data (compression flags, metadata, transform, tree).
    grid_pos: u64,
    /// File offset just past the grid's data.
    end_pos: u64,
}

/// What a descriptor's type string holds.
enum ValueKind {
    /// A scalar float grid with values of this many bytes (4 or 8).
    Float(usize),
    /// Anything else, with what to say.
    Refused { what: String, fix: &'static str },
}

fn value_kind(type_name: &str) -> ValueKind {
    let Some(rest) = type_name.strip_prefix("Tree_") else {
        return ValueKind::Refused {
            what: format!("a grid of type {type_name:?}, not an OpenVDB tree"),
            fix: "name a float grid",
        };
    };
    let (value, config) = rest.split_once('_').unwrap_or((rest, ""));
    let points = "rasterise the points into a float fog volume first (e.g. OpenVDB's points-to-volume or \
                  Houdini's VDB from Particles) and name that grid";
    match value {
        "float" | "double" if config == "5_4_3" => ValueKind::Float(if value == "float" { 4 } else { 8 }),
        "float" | "double" => ValueKind::Refused {
            what: format!("a {value} grid with tree configuration {config:?}"),
            fix: "re-save it with the standard 5_4_3 tree (the default of OpenVDB and Houdini)",
        },
        v if v.starts_with("ptdataidx") => ValueKind::Refused {
            what: format!("a point data grid (PointDataGrid, {type_name}): particles, not a density field"),
            fix: points,
        },
        v if v.starts_with("ptidx") => ValueKind::Refused {
            what: format!("a point index grid ({type_name}): particle indices, not a density field"),
            fix: points,
        },
        v if v.starts_with("vec") => ValueKind::Refused {
            what: format!("a vector grid ({v}, e.g. velocity), not a scalar density"),
            fix: "name a scalar float grid such as \"density\" (or store the vector's length as a float grid)",
        },
        v => ValueKind::Refused {
            what: format!("a grid of {v} values, not float density"),
            fix: "name a float (or double) grid such as \"density\"",
        },
    }
}

/// An OpenVDB file's grid descriptors, read without the grids' data.
struct VdbFile<'a> {
    path: &'a Path,
    grids: Vec<Descriptor>,
}

/// Reads little-endian values from an open file at a tracked offset, checking every length
/// against the bytes the file has before reading (or allocating) anything.
struct FileCursor<'a> {
    file: std::io::BufReader<std::fs::File>,
    pos: u64,
    len: u64,
    path: &'a Path,
    context: String,
}

impl<'a> FileCursor<'a> {
    fn new(file: std::fs::File, len: u64, path: &'a Path) -> Self {
        Self { file: std::io::BufReader::new(file), pos: 0, len, path, context: String::new() }
    }

    fn err(&self, at: u64, reason: impl Into<String>) -> VdbError {
        let reason = reason.into();
        VdbError::Format {
            path: self.path.to_owned(),
            offset: at,
            reason: if self.context.is_empty() { reason } else { format!("{}: {reason}", self.context) },
        }
    }

    fn io(&self, source: std::io::Error) -> VdbError {
        VdbError::Io { path: self.path.to_owned(), source }
    }

    fn remaining(&self) -> u64 {
        self.len.saturating_sub(self.pos)
    }

    fn check(&self, n: u64, what: &str) -> Result<(), VdbError> {
        if n > self.remaining() {
            return Err(self.err(
                self.pos,
                format!("{what} needs {n} bytes, but only {} are left (is the file truncated?)", self.remaining()),
            ));
        }
        Ok(())
    }

    fn seek(&mut self, to: u64) -> Result<(), VdbError> {
        let delta = i64::try_from(to).ok().zip(i64::try_from(self.pos).ok()).map(|(t, p)| t - p);
        match delta {
            Some(d) => self.file.seek_relative(d).map_err(|e| self.io(e))?,
            None => return Err(self.err(self.pos, format!("offset {to} lies outside the file"))),
        }
        self.pos = to;
        Ok(())
    }

    fn take(&mut self, n: u64, what: &str) -> Result<Vec<u8>, VdbError> {
        self.check(n, what)?;
        let bytes = input::read_exactly(&mut self.file, n).map_err(|e| self.io(e))?;
        self.pos += n;
        Ok(bytes)
    }

    fn skip(&mut self, n: u64, what: &str) -> Result<(), VdbError> {
        self.check(n, what)?;
        self.seek(self.pos + n)
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], VdbError> {
        let v = self.take(N as u64, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(&v);
        Ok(a)
    }

    fn u8(&mut self, what: &str) -> Result<u8, VdbError> {
        Ok(self.array::<1>(what)?[0])
    }
    fn u32(&mut self, what: &str) -> Result<u32, VdbError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    fn i32(&mut self, what: &str) -> Result<i32, VdbError> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }
    fn u64(&mut self, what: &str) -> Result<u64, VdbError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }
    fn i64(&mut self, what: &str) -> Result<i64, VdbError> {
        Ok(i64::from_le_bytes(self.array(what)?))
    }

    /// A `u32` length and that many bytes, as text; the length is checked first. These are
    /// names (of grids, types, metadata), so one longer than [`MAX_NAME`] is corruption.
    fn string(&mut self, what: &str) -> Result<String, VdbError> {
        let at = self.pos;
        let n = u64::from(self.u32(what)?);
        if n > self.remaining() || n > MAX_NAME {
            return Err(self.err(
                at,
                format!("{what} is {n} bytes long, expected at most {MAX_NAME} and the {} left", self.remaining()),
            ));
        }
        Ok(String::from_utf8_lossy(&self.take(n, what)?).into_owned())
    }

    /// Skips a metadata table (count, then name, type name, byte length and bytes each).
    fn skip_meta(&mut self) -> Result<(), VdbError> {
        let at = self.pos;
        let count = u64::from(self.u32("the metadata count")?);
        // Every entry takes at least 12 bytes: a count that cannot fit is corruption.
        if count > self.remaining() / 12 {
            return Err(
                self.err(at, format!("{count} metadata entries cannot fit in the {} bytes left", self.remaining()))
            );
        }
        for _ in 0..count {
            let key = self.string("a metadata name")?;
            self.string("a metadata type")?;
            let value_at = self.pos;
            let n = u64::from(self.u32("a metadata size")?);
            if n > self.remaining() {
                return Err(
                    self.err(value_at, format!("metadata {key:?} is {n} bytes, only {} are left", self.remaining()))
                );
            }
            self.skip(n, "a metadata value")?;
        }
        Ok(())
    }
}

/// Strips OpenVDB's unique-name suffix (`"\x1e"` and a number) from a descriptor name.
fn strip_suffix(name: &str) -> &str {
    name.split('\x1e').next().unwrap_or(name)
}

/// Reads a metadata table (count, then name, type name, byte length and bytes each) and
/// returns the `class` and `name` strings if present.
fn read_meta(cur: &mut Cursor<'_>) -> Result<(Option<String>, Option<String>), VdbError> {
    let at = cur.pos;
    let count = cur.u32("the metadata count")? as usize;
    // Every entry takes at least 12 bytes: a count that cannot fit is corruption.
    if count > cur.remaining() / 12 {
        return Err(cur.err(at, format!("{count} metadata entries cannot fit in the {} bytes left", cur.remaining())));
    }
    let (mut class, mut name) = (None, None);
    for _ in 0..count {
        let key = cur.string("a metadata name")?;
        let type_name = cur.string("a metadata type")?;
        let value_at = cur.pos;
        let n = cur.u32("a metadata size")? as usize;
        if n > cur.remaining() {
            return Err(cur.err(value_at, format!("metadata {key:?} is {n} bytes, only {} are left", cur.remaining())));
        }
        let value = cur.take(n, "a metadata value")?;
        if type_name == "string" {
            let text = String::from_utf8_lossy(value).into_owned();
            match key.as_str() {
                "class" => class = Some(text),
                "name" => name = Some(text),
                _ => {}
            }
        }
    }
    Ok((class, name))
}

impl<'a> VdbFile<'a> {
    /// Reads the header and the grid descriptors. Each descriptor's offsets are checked
    /// against the file's length before the next descriptor (which follows that grid's data)
    /// is sought; no grid data is read.
    fn parse(cur: &mut FileCursor<'a>) -> Result<Self, VdbError> {
        let path = cur.path;
        let magic = cur.u64("the magic number")?;
        if magic != VDB_MAGIC {
            return Err(cur.err(0, format!("magic number {magic:#x}, expected 0x56444220")));
        }
        let version = cur.u32("the file version")?;
        if !(222..=224).contains(&version) {
            return Err(VdbError::Unsupported {
                path: path.to_owned(),
                what: format!("OpenVDB file version {version}; kasumi reads versions 222 to 224 (OpenVDB 3 and later)"),
                fix: "re-save the file with a current OpenVDB (e.g. Houdini or `vdb_tool`)".to_owned(),
            });
        }
        let _library = (cur.u32("the library version")?, cur.u32("the library version")?);
        let has_offsets = cur.u8("the grid-offsets flag")? != 0;
        cur.skip(36, "the file's UUID")?;
        cur.skip_meta()?;
        if !has_offsets {
            return Err(VdbError::Unsupported {
                path: path.to_owned(),
                what: "the file was written as a stream, without grid offsets".to_owned(),
                fix: "re-save it to a file with OpenVDB (File::write, not Stream)".to_owned(),
            });
        }
        let at = cur.pos;
        let count = cur.i32("the grid count")?;
        // A descriptor takes at least 36 bytes (three string lengths, three offsets).
        if count < 0 || count as u64 > cur.remaining() / 36 {
            return Err(cur.err(at, format!("grid count {count} cannot fit in the {} bytes left", cur.remaining())));
        }
        let mut grids = Vec::with_capacity(count as usize);
        for i in 0..count {
            cur.context = format!("grid descriptor {i}");
            let name = cur.string("the grid name")?;
            let type_name = cur.string("the grid type")?;
            let instance_parent = cur.string("the instance parent's name")?;
            let at = cur.pos;
            let pos = [cur.i64("the grid position")?, cur.i64("the block position")?, cur.i64("the end position")?];
            let ok = u64::try_from(pos[0]).is_ok_and(|p| p >= cur.pos)
                && pos[0] <= pos[1]
                && pos[1] <= pos[2]
                && u64::try_from(pos[2]).is_ok_and(|p| p <= cur.len);
            if !ok {
                return Err(cur.err(
                    at,
                    format!(
                        "grid data at bytes {}..{} (blocks at {}), expected within bytes {}..{} of the {}-byte file \
                         (is it truncated?)",
                        pos[0], pos[2], pos[1], cur.pos, cur.len, cur.len
                    ),
                ));
            }
            let (type_name, half) = match type_name.strip_suffix("_HalfFloat") {
                Some(t) => (t.to_owned(), true),
                None => (type_name, false),
            };
            grids.push(Descriptor {
                name: strip_suffix(&name).to_owned(),
                type_name,
                half,
                instance_parent: strip_suffix(&instance_parent).to_owned(),
                grid_pos: pos[0] as u64,
                end_pos: pos[2] as u64,
            });
            // The next descriptor follows this grid's data.
            if i + 1 < count {
                cur.seek(pos[2] as u64)?;
            }
        }
        cur.context.clear();
        Ok(Self { path, grids })
    }

    /// The bytes of grid `d` (its metadata, transform and tree), read from the file.
    fn grid_bytes(&self, cur: &mut FileCursor<'_>, d: &Descriptor) -> Result<Vec<u8>, VdbError> {
        let n = d.end_pos - d.grid_pos;
        if n > MAX_FILE {
            return Err(too_large(self.path, n));
        }
        cur.context = format!("grid {:?}", d.name);
        cur.seek(d.grid_pos)?;
        let bytes = cur.take(n, "the grid's data")?;
        cur.context.clear();
        Ok(bytes)
    }

    fn choose(&self, wanted: Option<&str>, lenient: bool) -> Result<&Descriptor, VdbError> {
        let listing: Vec<GridListing> =
            self.grids.iter().map(|g| GridListing { name: g.name.clone(), kind: g.type_name.clone() }).collect();
        Ok(&self.grids[choose(self.path, &listing, wanted, lenient)?])
    }

    fn read_grid(&self, file: &mut FileCursor<'_>, d: &Descriptor) -> Result<SparseGrid, VdbError> {
        let value_size = match value_kind(&d.type_name) {
            ValueKind::Float(n) => n,
            ValueKind::Refused { what, fix } => {
                return Err(VdbError::Unsupported {
                    path: self.path.to_owned(),
                    what: format!("grid {:?} is {what}", d.name),
                    fix: fix.to_owned(),
                });
            }
        };
        // An instance shares its parent's tree: read the parent's data with this grid's name.
        let data_of = if d.instance_parent.is_empty() {
            d
        } else {
            self.grids.iter().find(|g| g.name == d.instance_parent).ok_or_else(|| VdbError::Format {
                path: self.path.to_owned(),
                offset: d.grid_pos,
                reason: format!(
                    "grid {:?} is an instance of {:?}, which is not in the file",
                    d.name, d.instance_parent
                ),
            })?
        };
        let own = self.grid_bytes(file, d)?;
        let parent = if std::ptr::eq(data_of, d) { None } else { Some(self.grid_bytes(file, data_of)?) };
        let mut cur = Cursor::new(&own, self.path);
        cur.base = d.grid_pos;
        cur.context = format!("grid {:?}", d.name);
        let compression = cur.u32("the grid's compression flags")?;
        if compression & !(COMPRESS_ZIP | COMPRESS_ACTIVE_MASK | COMPRESS_BLOSC) != 0 {
            return Err(
                cur.err(0, format!("compression flags {compression:#x}, expected a combination of 0x1, 0x2, 0x4"))
            );
        }
        let (class, meta_name) = read_meta(&mut cur)?;
        let class = match class.as_deref() {
            Some("fog volume") => GridClass::FogVolume,
            Some("level set") => GridClass::LevelSet,
            None | Some("unknown") | Some("") => GridClass::Unknown,
            Some(other) => GridClass::Other(other.to_owned()),
        };
        let map = read_transform(&mut cur)?;
        if let Some(bytes) = &parent {
            // Skip the parent's metadata and transform to reach its tree.
            let context = cur.context.clone();
            cur = Cursor::new(bytes, self.path);
            cur.base = data_of.grid_pos;
            cur.context = context;
            cur.u32("the parent's compression flags")?;
            read_meta(&mut cur)?;
            read_transform(&mut cur)?;
        }
        let mut tree = TreeReader {
            cur,
            half: data_of.half,
            value_size,
            compression,
            background: 0.0,
            leaves: Vec::new(),
            tiles: Vec::new(),
        };
        tree.read()?;
        Ok(SparseGrid {
            name: meta_name.filter(|n| !n.is_empty()).unwrap_or_else(|| d.name.clone()),
            class,
            background: tree.background,
            map,
            leaves: tree.leaves,
            tiles: tree.tiles,
        })
    }
}

fn read_transform(cur: &mut Cursor<'_>) -> Result<IndexMap, VdbError> {
    let at = cur.pos;
    let kind = cur.string("the transform's map type")?;
    let (scale, translation) = match kind.as_str() {
        "UniformScaleMap" | "ScaleMap" => {
            let scale = cur.dvec3("the map's scale")?;
            // Voxel size, inverse scale, inverse squared, inverse doubled: derived values.
            cur.take(4 * 24, "the map's derived values")?;
            (scale, DVec3::ZERO)
        }
        "UniformScaleTranslateMap" | "ScaleTranslateMap" => {
            let translation = cur.dvec3("the map's translation")?;
            let scale = cur.dvec3("the map's scale")?;
            cur.take(4 * 24, "the map's derived values")?;
            (scale, translation)
        }
        "TranslationMap" => (DVec3::ONE, cur.dvec3("the map's translation")?),
        "AffineMap" => {
            // Row-major 4×4 acting on row vectors: translation in the last row.
            let mut m = [0.0f64; 16];
            for v in &mut m {
                *v = cur.f64("the affine matrix")?;
            }
            let off_diagonal = [1, 2, 3, 4, 6, 7, 8, 9, 11];
            if off_diagonal.iter().any(|&i| m[i] != 0.0) || m[15] != 1.0 {
                return Err(VdbError::Unsupported {
                    path: cur.path.to_owned(),
                    what: format!("{}: the transform is an AffineMap with rotation or shear", cur.context),
                    fix: "resample the grid to an axis-aligned transform (kasumi reads scale and translation; \
                          rotate the volume in the scene instead)"
                        .to_owned(),
                });
            }
            (DVec3::new(m[0], m[5], m[10]), DVec3::new(m[12], m[13], m[14]))
        }
        other => {
            return Err(VdbError::Unsupported {
                path: cur.path.to_owned(),
                what: format!("{}: the transform is a {other:?}, which kasumi does not read", cur.context),
                fix: "resample the grid to a UniformScaleMap, ScaleMap, ScaleTranslateMap, TranslationMap or \
                      axis-aligned AffineMap (e.g. Houdini's VDB Resample)"
                    .to_owned(),
            });
        }
    };
    if !(scale.is_finite() && scale.min_element() > 0.0 && translation.is_finite()) {
        return Err(cur.err(
            at,
            format!(
                "{kind} with voxel size {scale} and translation {translation}: the voxel size must be finite and > 0"
            ),
        ));
    }
    Ok(IndexMap { scale, translation })
}

struct TreeReader<'a> {
    cur: Cursor<'a>,
    half: bool,
    value_size: usize,
    compression: u32,
    background: f32,
    leaves: Vec<Leaf>,
    tiles: Vec<Tile>,
}

impl TreeReader<'_> {
    fn full_value(&mut self, what: &str) -> Result<f32, VdbError> {
        Ok(if self.value_size == 8 { self.cur.f64(what)? as f32 } else { self.cur.f32(what)? })
    }

    fn read(&mut self) -> Result<(), VdbError> {
        let grid = self.cur.context.clone();
        let at = self.cur.pos;
        let buffers = self.cur.i32("the tree's buffer count")?;
        if buffers != 1 {
            return Err(self
                .cur
                .err(at, format!("{buffers} buffers per node; only single-buffer trees exist since OpenVDB 3")));
        }
        self.background = self.full_value("the background value")?;
        let at = self.cur.pos;
        let tiles = self.cur.u32("the root's tile count")? as usize;
        let children = self.cur.u32("the root's child count")? as usize;
        let tile_bytes = 12 + self.value_size + 1;
        if tiles.saturating_mul(tile_bytes).saturating_add(children.saturating_mul(12)) > self.cur.remaining() {
            return Err(self
                .cur
                .err(at, format!("{tiles} root tiles and {children} children cannot fit in the bytes left")));
        }
        for _ in 0..tiles {
            let at = self.cur.pos;
            let origin = self.cur.ivec3("a root tile's origin")?;
            let value = self.full_value("a root tile's value")?;
            let active = self.cur.u8("a root tile's state")? != 0;
            self.check_origin(origin, 4096, at, "root tile")?;
            self.keep_tile(Tile { origin, size: 4096, value, active });
        }
        for _ in 0..children {
            let at = self.cur.pos;
            let origin = self.cur.ivec3("a root child's origin")?;
            self.check_origin(origin, 4096, at, "internal node")?;
            self.internal(origin, 5, &grid)?;
        }
        // The buffers: every leaf again, in the same order, with its values.
        for i in 0..self.leaves.len() {
            let origin = self.leaves[i].origin;
            self.cur.context = format!("{grid}, leaf at {origin}");
            let words = self.cur.mask(8, "a leaf's value mask")?;
            let values = self.values(512, &words)?;
            let leaf = &mut self.leaves[i];
            leaf.active.copy_from_slice(&words);
            leaf.values = values;
        }
        self.cur.context = grid;
        Ok(())
    }

    fn check_origin(&self, origin: IVec3, size: i32, at: usize, what: &str) -> Result<(), VdbError> {
        // Aligned and far enough from i32::MAX that the whole block's indices exist.
        if (origin & (size - 1)) != IVec3::ZERO || origin.max_element() > i32::MAX - (size - 1) {
            return Err(self.cur.err(at, format!("{what} origin {origin} is not a multiple of {size}")));
        }
        Ok(())
    }

    fn keep_tile(&mut self, t: Tile) {
        // Inactive background tiles are what the background means anyway.
        if t.active || t.value != self.background {
            self.tiles.push(t);
        }
    }

    /// An internal node's topology: its masks, tile values and (recursively) children.
    fn internal(&mut self, origin: IVec3, log2: u32, grid: &str) -> Result<(), VdbError> {
        self.cur.context = format!("{grid}, internal node ({}³) at {origin}", 1 << log2);
        let n = 1usize << (3 * log2);
        let child_mask = self.cur.mask(n / 64, "a child mask")?;
        let value_mask = self.cur.mask(n / 64, "a value mask")?;
        let values = self.values(n, &value_mask)?;
        let child_log2 = if log2 == 5 { 7 } else { 3 };
        let dim = (1usize << log2) - 1;
        let local =
            |i: usize| IVec3::new((i >> (2 * log2)) as i32, ((i >> log2) & dim) as i32, (i & dim) as i32) << child_log2;
        for (i, &value) in values.iter().enumerate() {
            if !bit(&child_mask, i) {
                self.keep_tile(Tile {
                    origin: origin + local(i),
                    size: 1 << child_log2,
                    value,
                    active: bit(&value_mask, i),
                });
            }
        }
        for i in (0..n).filter(|&i| bit(&child_mask, i)) {
            let child = origin + local(i);
            if log2 == 5 {
                self.internal(child, 4, grid)?;
            } else {
                if self.leaves.len() >= MAX_LEAVES {
                    return Err(self.cur.err(self.cur.pos, format!("more than {MAX_LEAVES} leaves")));
                }
                let words = self.cur.mask(8, "a leaf's value mask")?;
                let mut active = [0u64; 8];
                active.copy_from_slice(&words);
                self.leaves.push(Leaf { origin: child, active, values: Vec::new() });
            }
        }
        Ok(())
    }

    /// `readCompressedValues`: a node's `count` values, of which only the active ones may be
    /// stored (the rest rebuilt from the flag, the inactive values and a selection mask).
    fn values(&mut self, count: usize, mask: &[u64]) -> Result<Vec<f32>, VdbError> {
        let at = self.cur.pos;
        let flag = self.cur.u8("a node's compression flag")?;
        if flag > NO_MASK_AND_ALL_VALS {
            return Err(self.cur.err(at, format!("node compression flag {flag}, expected 0 to 6")));
        }
        let bg = self.background;
        let mut inactive1 = bg;
        let mut inactive0 = if flag == NO_MASK_OR_INACTIVE_VALS { bg } else { -bg };
        if matches!(flag, NO_MASK_AND_ONE_INACTIVE_VAL | MASK_AND_ONE_INACTIVE_VAL | MASK_AND_TWO_INACTIVE_VALS) {
            inactive0 = self.full_value("an inactive value")?;
            if flag == MASK_AND_TWO_INACTIVE_VALS {
                inactive1 = self.full_value("the second inactive value")?;
            }
        }
        let selection =
            if matches!(flag, MASK_AND_NO_INACTIVE_VALS | MASK_AND_ONE_INACTIVE_VAL | MASK_AND_TWO_INACTIVE_VALS) {
                Some(self.cur.mask(count / 64, "a selection mask")?)
            } else {
                None
            };
        let masked = self.compression & COMPRESS_ACTIVE_MASK != 0 && flag != NO_MASK_AND_ALL_VALS;
        let stored = if masked { mask.iter().map(|w| w.count_ones() as usize).sum() } else { count };
        // OpenVDB writes nothing at all for an empty half-float array.
        let data = if self.half && stored == 0 { Vec::new() } else { self.data(stored)? };
        if stored == count {
            return Ok(data);
        }
        let mut out = Vec::with_capacity(count);
        let mut k = 0;
        for i in 0..count {
            if bit(mask, i) {
                out.push(data[k]);
                k += 1;
            } else if selection.as_ref().is_some_and(|s| bit(s, i)) {
                out.push(inactive1);
            } else {
                out.push(inactive0);
            }
        }
        Ok(out)
    }

    /// `readData`: `n` values, raw, zip- or Blosc-compressed, as half or full floats.
    fn data(&mut self, n: usize) -> Result<Vec<f32>, VdbError> {
        let size = if self.half { 2 } else { self.value_size };
        let nbytes = n * size;
        let raw: Cow<'_, [u8]> = if self.compression & (COMPRESS_BLOSC | COMPRESS_ZIP) != 0 {
            let at = self.cur.pos;
            let chunk = self.cur.i64("a chunk size")?;
            if chunk <= 0 {
                if chunk.unsigned_abs() != nbytes as u64 {
                    return Err(self.cur.err(
                        at,
                        format!("an uncompressed chunk of {} bytes, expected {nbytes}", chunk.unsigned_abs()),
                    ));
                }
                Cow::Borrowed(self.cur.take(nbytes, "uncompressed values")?)
            } else {
                let len = usize::try_from(chunk).unwrap_or(usize::MAX);
                if len > self.cur.remaining() {
                    return Err(self.cur.err(
                        at,
                        format!("a {len}-byte compressed chunk, but only {} bytes are left", self.cur.remaining()),
                    ));
                }
                let src = self.cur.take(len, "compressed values")?;
                let out = if self.compression & COMPRESS_BLOSC != 0 {
                    codec::blosc(src, nbytes)
                } else {
                    codec::unzip(src, nbytes)
                };
                Cow::Owned(out.map_err(|e| self.cur.err(at + 8, e))?)
            }
        } else {
            Cow::Borrowed(self.cur.take(nbytes, "values")?)
        };
        Ok(match size {
            2 => raw.chunks_exact(2).map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]]))).collect(),
            4 => raw.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
            _ => raw
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32)
                .collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_floats() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x0001), 2f32.powi(-24));
        assert_eq!(f16_to_f32(0x7bff), 65504.0);
        assert!(f16_to_f32(0x7c00).is_infinite());
        assert!(f16_to_f32(0x7e00).is_nan());
        assert_eq!(f16_to_f32(0x3555), 0.333_251_95);
    }

    #[test]
    fn type_names() {
        assert!(matches!(value_kind("Tree_float_5_4_3"), ValueKind::Float(4)));
        assert!(matches!(value_kind("Tree_double_5_4_3"), ValueKind::Float(8)));
        let ValueKind::Refused { what, .. } = value_kind("Tree_ptdataidx32_5_4_3") else { panic!() };
        assert!(what.contains("point data"), "{what}");
        let ValueKind::Refused { what, .. } = value_kind("Tree_vec3s_5_4_3") else { panic!() };
        assert!(what.contains("vector"), "{what}");
    }

    /// f32 to binary16 by truncation: exact for the values the tests use.
    fn f32_to_f16(v: f32) -> u16 {
        if v == 0.0 {
            return 0;
        }
        let b = v.to_bits();
        (((b >> 16) & 0x8000) | ((((b >> 23) & 0xff) - 112) << 10) | ((b >> 13) & 0x3ff)) as u16
    }

    /// A minimal OpenVDB file: one fog grid "density" with a ScaleTranslateMap (voxel size
    /// 0.5, translation (1, 2, 3)), one leaf at the origin with active voxels (0,0,0) = 1 and
    /// (1,2,3) = 0.25, and an active 8³ tile of 0.5 at (0, 0, 8).
    fn test_vdb(compression: u32, half: bool) -> Vec<u8> {
        fn string(out: &mut Vec<u8>, s: &str) {
            out.extend_from_slice(&(s.len() as u32).to_le_bytes());
            out.extend_from_slice(s.as_bytes());
        }
        let values = |out: &mut Vec<u8>, all: &[f32], mask: &[u64], flag: u8| {
            out.push(flag);
            let stored: Vec<f32> = if compression & COMPRESS_ACTIVE_MASK != 0 && flag != NO_MASK_AND_ALL_VALS {
                all.iter().enumerate().filter(|(i, _)| bit(mask, *i)).map(|(_, v)| *v).collect()
            } else {
                all.to_vec()
            };
            if half && stored.is_empty() {
                return;
            }
            let raw: Vec<u8> = if half {
                stored.iter().flat_map(|v| f32_to_f16(*v).to_le_bytes()).collect()
            } else {
                stored.iter().flat_map(|v| v.to_le_bytes()).collect()
            };
            if compression & COMPRESS_BLOSC != 0 {
                let c = codec::blosc_lz4_for_tests(&raw, 4, 4096);
                out.extend_from_slice(&(c.len() as i64).to_le_bytes());
                out.extend_from_slice(&c);
            } else if compression & COMPRESS_ZIP != 0 {
                use std::io::Write;
                let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
                z.write_all(&raw).unwrap();
                let c = z.finish().unwrap();
                out.extend_from_slice(&(c.len() as i64).to_le_bytes());
                out.extend_from_slice(&c);
            } else {
                out.extend_from_slice(&raw);
            }
        };
        let mut out = Vec::new();
        out.extend_from_slice(&VDB_MAGIC.to_le_bytes());
        out.extend_from_slice(&222u32.to_le_bytes());
        out.extend_from_slice(&9u32.to_le_bytes());
        out.extend_from_slice(&0u32.to_le_bytes());
        out.push(1);
        out.extend_from_slice(b"00000000-0000-0000-0000-000000000000");
        out.extend_from_slice(&0u32.to_le_bytes());
        out.extend_from_slice(&1i32.to_le_bytes());
        string(&mut out, "density");
        string(&mut out, if half { "Tree_float_5_4_3_HalfFloat" } else { "Tree_float_5_4_3" });
        string(&mut out, "");
        let pos_at = out.len();
        out.extend_from_slice(&[0; 24]);
        let grid_pos = out.len();
        out.extend_from_slice(&compression.to_le_bytes());
        out.extend_from_slice(&1u32.to_le_bytes());
        string(&mut out, "class");
        string(&mut out, "string");
        string(&mut out, "fog volume");
        string(&mut out, "ScaleTranslateMap");
        for v in [1.0, 2.0, 3.0, 0.5, 0.5, 0.5].into_iter().chain([0.0; 12]) {
            out.extend_from_slice(&f64::to_le_bytes(v));
        }
        out.extend_from_slice(&1i32.to_le_bytes());
        out.extend_from_slice(&0f32.to_le_bytes());
        out.extend_from_slice(&0u32.to_le_bytes());
        out.extend_from_slice(&1u32.to_le_bytes());
        out.extend_from_slice(&[0; 12]);
        // Upper node: child 0, no tiles.
        let mut child5 = vec![0u64; 512];
        child5[0] = 1;
        let masks = |out: &mut Vec<u8>, m: &[u64]| m.iter().for_each(|w| out.extend_from_slice(&w.to_le_bytes()));
        masks(&mut out, &child5);
        masks(&mut out, &[0u64; 512]);
        values(&mut out, &[0.0; 32768], &[0u64; 512], NO_MASK_OR_INACTIVE_VALS);
        // Lower node: child 0 (the leaf), active tile at offset 1 = (0, 0, 8).
        let mut child4 = vec![0u64; 64];
        child4[0] = 1;
        let mut value4 = vec![0u64; 64];
        value4[0] = 2;
        masks(&mut out, &child4);
        masks(&mut out, &value4);
        let mut tiles = vec![0.0; 4096];
        tiles[1] = 0.5;
        values(&mut out, &tiles, &value4, NO_MASK_AND_ALL_VALS);
        let mut leaf_mask = [0u64; 8];
        let n = (1 << 6) | (2 << 3) | 3;
        leaf_mask[0] = 1;
        leaf_mask[n / 64] |= 1 << (n % 64);
        masks(&mut out, &leaf_mask);
        let block_pos = out.len();
        masks(&mut out, &leaf_mask);
        let mut leaf = vec![0.0; 512];
        leaf[0] = 1.0;
        leaf[n] = 0.25;
        values(&mut out, &leaf, &leaf_mask, NO_MASK_OR_INACTIVE_VALS);
        let end_pos = out.len();
        for (k, p) in [grid_pos, block_pos, end_pos].into_iter().enumerate() {
            out[pos_at + 8 * k..pos_at + 8 * k + 8].copy_from_slice(&(p as i64).to_le_bytes());
        }
        out
    }

    #[test]
    fn every_compression_and_precision_reads_the_same_grid() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.vdb");
        for compression in [
            0,
            COMPRESS_ZIP,
            COMPRESS_BLOSC,
            COMPRESS_ACTIVE_MASK,
            COMPRESS_ZIP | COMPRESS_ACTIVE_MASK,
            COMPRESS_BLOSC | COMPRESS_ACTIVE_MASK,
        ] {
            for half in [false, true] {
                let bytes = test_vdb(compression, half);
                std::fs::write(&p, &bytes).unwrap();
                let what = format!("compression {compression:#x}, half {half}");
                let d = load_density(&p, Some("density"), None, &LoadOptions::default()).expect(&what);
                assert_eq!(d.class, GridClass::FogVolume, "{what}");
                assert_eq!(d.active_voxels, 2 + 512, "{what}");
                assert_eq!((d.index_min, d.dims), (IVec3::ZERO, UVec3::new(8, 8, 16)), "{what}");
                let at = |x: usize, y: usize, z: usize| d.density[(z * 8 + y) * 8 + x];
                assert_eq!((at(0, 0, 0), at(1, 2, 3), at(1, 1, 1)), (1.0, 0.25, 0.0), "{what}");
                assert!((0..8).all(|x| at(x, 7, 8) == 0.5 && at(x, 0, 15) == 0.5), "{what}: the tile is expanded");
                assert_eq!(d.world_min, DVec3::new(0.75, 1.75, 2.75), "{what}");
                assert_eq!(d.world_max, DVec3::new(4.75, 5.75, 10.75), "{what}");
                // Every cut fails, and no flipped byte panics.
                for cut in (0..bytes.len()).step_by(bytes.len() / 61 + 1) {
                    std::fs::write(&p, &bytes[..cut]).unwrap();
                    assert!(load_density(&p, None, None, &LoadOptions::default()).is_err(), "{what}: cut at {cut}");
                }
                for i in (0..bytes.len()).step_by(bytes.len() / 97 + 1) {
                    let mut bad = bytes.clone();
                    bad[i] ^= 0xa5;
                    std::fs::write(&p, &bad).unwrap();
                    let _ = load_density(&p, None, None, &LoadOptions::default());
                }
            }
        }
    }

    #[test]
    fn dense_sampling_expands_tiles_and_uses_the_background() {
        let mut values = vec![0.0; 512];
        values[0] = 2.0;
        let mut active = [0u64; 8];
        active[0] = 1;
        let g = SparseGrid {
            name: "d".into(),
            class: GridClass::FogVolume,
            background: 0.25,
            map: IndexMap { scale: DVec3::ONE, translation: DVec3::ZERO },
            leaves: vec![Leaf { origin: IVec3::new(8, 0, 0), active, values }],
            tiles: vec![Tile { origin: IVec3::ZERO, size: 8, value: 1.0, active: true }],
        };
        assert_eq!(g.active_voxel_count(), 513);
        assert_eq!(g.active_bbox(), Some((IVec3::ZERO, IVec3::new(8, 7, 7))));
        let d = g.sample_box(IVec3::new(7, 0, 0), UVec3::new(3, 1, 1));
        assert_eq!(d, vec![1.0, 2.0, 0.0]);
        let d = g.sample_box(IVec3::new(-1, 0, 0), UVec3::new(2, 1, 1));
        assert_eq!(d, vec![0.25, 1.0]);
    }
}

//! NanoVDB `.nvdb` files (major version 32): float grids in NanoVDB's flat layout, stored
//! raw, zip- or Blosc-compressed, read into the same [`SparseGrid`] as `.vdb` files (see
//! [`super::vdb`] for the voxel-centre convention and how grids become density).
//!
//! A file is a 16-byte header (magic `NanoVDB0`, version, grid count, codec), then for each
//! grid a 176-byte description (sizes, type, class, boxes, name length, codec), its name and
//! its data. The data decompresses to the grid's buffer: `GridData` (672 bytes: name, map,
//! class, type), `TreeData` (64 bytes: node offsets and counts), the root (background and a
//! table of 32-byte tiles keyed by origin), then the 32³ upper and 16³ lower internal nodes
//! (masks and a table of 8-byte entries, a value or a child's byte offset) and the 8³ leaves
//! (mask and 512 values). The tree is walked from the root by those offsets, each checked to
//! lie inside the buffer; the number of nodes visited is bounded by what the buffer can hold.
//! Grid names may be empty (converters often drop them): such a file's only grid answers to
//! any name.

use std::path::Path;

use glam::{DVec3, IVec3};

use super::codec;
use super::vdb::{Cursor, GridClass, GridListing, IndexMap, Leaf, MAX_LEAVES, SparseGrid, Tile, VdbError};

const FILE_HEADER: usize = 16;
const META: usize = 176;
const GRID_DATA: usize = 672;
const TREE_DATA: usize = 64;
const ROOT_DATA: usize = 64;
const ROOT_TILE: usize = 32;
const UPPER: usize = 32 + 2 * 4096 + 32 + 32768 * 8;
const LOWER: usize = 32 + 2 * 512 + 32 + 4096 * 8;
const LEAF: usize = 96 + 512 * 4;
/// Largest decompressed grid accepted.
const MAX_GRID: u64 = 8 << 30;

fn version_string(v: u32) -> String {
    format!("{}.{}.{}", v >> 21, (v >> 10) & 0x7ff, v & 0x3ff)
}

/// Checks the 16-byte file header (in `head`, the file's first bytes) and that the grid
/// descriptions it announces fit in the file's `len` bytes, before the rest is read.
pub(crate) fn check_header(head: &[u8], len: u64, path: &Path) -> Result<(), VdbError> {
    let mut cur = Cursor::new(head, path);
    let magic = cur.take(8, "the magic number")?;
    if magic != b"NanoVDB0" && magic != b"NanoVDB2" {
        return Err(cur.err(0, format!("magic {:?}, expected \"NanoVDB0\"", String::from_utf8_lossy(magic))));
    }
    let version = cur.u32("the version")?;
    if version >> 21 != 32 {
        return Err(VdbError::Unsupported {
            path: path.to_owned(),
            what: format!("NanoVDB version {}; kasumi reads major version 32", version_string(version)),
            fix: "re-convert the grid with a NanoVDB of major version 32 (OpenVDB 9 to 12)".to_owned(),
        });
    }
    let at = cur.pos;
    let count = u64::from(u16::from_le_bytes(cur.array::<2>("the grid count")?));
    let need = FILE_HEADER as u64 + count * META as u64;
    if need > len {
        return Err(
            cur.err(at, format!("{count} grids need at least {need} bytes, the file has {len} (is it truncated?)"))
        );
    }
    Ok(())
}

struct Entry<'a> {
    name: String,
    grid_size: u64,
    codec: u16,
    data: &'a [u8],
    data_at: usize,
}

/// A parsed `.nvdb` file: each grid's description and (still compressed) data.
pub(crate) struct NanoFile<'a> {
    path: &'a Path,
    grids: Vec<Entry<'a>>,
}

fn type_name(t: u32) -> &'static str {
    const NAMES: [&str; 27] = [
        "unknown",
        "float",
        "double",
        "int16",
        "int32",
        "int64",
        "vec3f",
        "vec3d",
        "mask",
        "half",
        "uint32",
        "boolean",
        "rgba8",
        "fp4",
        "fp8",
        "fp16",
        "fpN",
        "vec4f",
        "vec4d",
        "index",
        "onindex",
        "indexmask",
        "onindexmask",
        "pointindex",
        "vec3u8",
        "vec3u16",
        "uint8",
    ];
    NAMES.get(t as usize).copied().unwrap_or("unknown")
}

impl<'a> NanoFile<'a> {
    pub(crate) fn parse(bytes: &'a [u8], path: &'a Path) -> Result<Self, VdbError> {
        check_header(bytes, bytes.len() as u64, path)?;
        let mut cur = Cursor::new(bytes, path);
        cur.pos = 12;
        let count = u16::from_le_bytes(cur.array::<2>("the grid count")?) as usize;
        cur.pos = FILE_HEADER;
        let mut grids = Vec::with_capacity(count);
        for i in 0..count {
            cur.context = format!("grid {i}");
            let at = cur.pos;
            let meta = cur.take(META, "the grid's description")?;
            let u64_at = |o: usize| u64::from_le_bytes(meta[o..o + 8].try_into().unwrap_or([0; 8]));
            let u32_at = |o: usize| u32::from_le_bytes(meta[o..o + 4].try_into().unwrap_or([0; 4]));
            let (grid_size, file_size) = (u64_at(0), u64_at(8));
            let name_size = u32_at(136) as usize;
            let codec = u16::from_le_bytes([meta[168], meta[169]]);
            if name_size > cur.remaining() {
                return Err(
                    cur.err(at + 136, format!("a {name_size}-byte name, only {} bytes are left", cur.remaining()))
                );
            }
            let name_bytes = cur.take(name_size, "the grid name")?;
            let name = String::from_utf8_lossy(name_bytes.split(|&b| b == 0).next().unwrap_or(&[])).into_owned();
            let data_at = cur.pos;
            if file_size > cur.remaining() as u64 {
                return Err(cur.err(
                    at + 8,
                    format!(
                        "grid data of {file_size} bytes, only {} are left (is the file truncated?)",
                        cur.remaining()
                    ),
                ));
            }
            let data = cur.take(file_size as usize, "the grid data")?;
            grids.push(Entry { name, grid_size, codec, data, data_at });
        }
        Ok(Self { path, grids })
    }

    pub(crate) fn listing(&self) -> Vec<GridListing> {
        self.grids.iter().map(|g| GridListing { name: g.name.clone(), kind: "NanoVDB grid".to_owned() }).collect()
    }

    /// The grid's buffer, decompressed.
    fn buffer(&self, e: &Entry<'a>) -> Result<Vec<u8>, VdbError> {
        let err = |at: usize, reason: String| VdbError::Format {
            path: self.path.to_owned(),
            offset: (e.data_at + at) as u64,
            reason: format!("grid {:?}: {reason}", e.name),
        };
        let bound = match e.codec {
            0 => e.data.len() as u64,
            // Neither codec expands data by more than about 1000 times.
            _ => (e.data.len() as u64).saturating_mul(1100).saturating_add(1 << 20),
        };
        if e.grid_size > bound.min(MAX_GRID) || (e.grid_size as usize) < GRID_DATA + TREE_DATA {
            return Err(err(
                0,
                format!("a grid of {} bytes cannot come from {} stored bytes", e.grid_size, e.data.len()),
            ));
        }
        let size = e.grid_size as usize;
        match e.codec {
            0 => {
                if e.data.len() != size {
                    return Err(err(0, format!("{} stored bytes for a {size}-byte uncompressed grid", e.data.len())));
                }
                Ok(e.data.to_vec())
            }
            1 => {
                let n = e.data.get(..8).map_or(u64::MAX, |b| u64::from_le_bytes(b.try_into().unwrap_or([0xff; 8])));
                let z = usize::try_from(n).ok().and_then(|n| e.data.get(8..8usize.checked_add(n)?));
                let z = z.ok_or_else(|| err(0, format!("a {n}-byte zip stream does not fit in the grid's data")))?;
                codec::unzip(z, size).map_err(|m| err(8, m))
            }
            2 => {
                let mut out = Vec::new();
                let mut pos = 0usize;
                while out.len() < size {
                    let n = e.data.get(pos..pos + 8).map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0xff; 8])));
                    let n =
                        n.ok_or_else(|| err(pos, format!("the Blosc data ends after {} of {size} bytes", out.len())))?;
                    let chunk = usize::try_from(n)
                        .ok()
                        .and_then(|n| e.data.get(pos + 8..(pos + 8).checked_add(n)?))
                        .ok_or_else(|| err(pos, format!("a {n}-byte Blosc chunk does not fit in the grid's data")))?;
                    let nbytes =
                        chunk.get(4..8).map_or(0, |b| u32::from_le_bytes(b.try_into().unwrap_or([0; 4])) as usize);
                    if nbytes == 0 || nbytes > size - out.len() {
                        return Err(err(
                            pos + 8,
                            format!("a Blosc chunk of {nbytes} bytes where {} remain", size - out.len()),
                        ));
                    }
                    out.extend(codec::blosc(chunk, nbytes).map_err(|m| err(pos + 8, m))?);
                    pos += 8 + chunk.len();
                }
                Ok(out)
            }
            c => Err(VdbError::Unsupported {
                path: self.path.to_owned(),
                what: format!("grid {:?} uses codec {c}; kasumi reads none (0), zip (1) and Blosc (2)", e.name),
                fix: "re-save it with nanovdb_convert using zip or Blosc".to_owned(),
            }),
        }
    }

    pub(crate) fn read_grid(&self, index: usize) -> Result<SparseGrid, VdbError> {
        let e = &self.grids[index];
        let buf = self.buffer(e)?;
        let mut cur = Cursor::new(&buf, self.path);
        cur.context = format!("grid {:?} (offsets in its decompressed buffer)", e.name);
        let magic = cur.take(8, "the grid's magic number")?;
        if magic != b"NanoVDB0" && magic != b"NanoVDB1" {
            return Err(cur.err(0, format!("grid magic {:?}, expected \"NanoVDB0\"", String::from_utf8_lossy(magic))));
        }
        let stored_name = &buf[40..296];
        let name = String::from_utf8_lossy(stored_name.split(|&b| b == 0).next().unwrap_or(&[])).into_owned();
        let name = if name.is_empty() { e.name.clone() } else { name };
        cur.pos = 384;
        let mut m = [0.0f64; 9];
        for v in &mut m {
            *v = cur.f64("the map")?;
        }
        cur.pos = 528;
        let translation = cur.dvec3("the map's translation")?;
        let unsupported =
            |what: String, fix: &str| VdbError::Unsupported { path: self.path.to_owned(), what, fix: fix.to_owned() };
        if [1, 2, 3, 5, 6, 7].iter().any(|&i| m[i] != 0.0) {
            return Err(unsupported(
                format!("grid {name:?}'s index-to-world map rotates or shears"),
                "resample the grid to an axis-aligned transform and rotate the volume in the scene instead",
            ));
        }
        let scale = DVec3::new(m[0], m[4], m[8]);
        if !(scale.is_finite() && scale.min_element() > 0.0 && translation.is_finite()) {
            return Err(cur.err(
                384,
                format!("voxel size {scale}, translation {translation}: the voxel size must be finite and > 0"),
            ));
        }
        cur.pos = 632;
        let class = cur.u32("the grid class")?;
        let gtype = cur.u32("the grid type")?;
        let points = "rasterise the points into a float fog volume first and name that grid";
        match (class, gtype) {
            (4 | 5, _) | (_, 23) => {
                return Err(unsupported(
                    format!("grid {name:?} is a point grid: particles, not a density field"),
                    points,
                ));
            }
            (_, 1) => {}
            (_, 6 | 7 | 17 | 18 | 24 | 25) => {
                return Err(unsupported(
                    format!("grid {name:?} is a vector grid ({}), not a scalar density", type_name(gtype)),
                    "name a scalar float grid such as \"density\"",
                ));
            }
            (_, 13..=16) => {
                return Err(unsupported(
                    format!("grid {name:?} holds quantised {} values", type_name(gtype)),
                    "re-convert it to a plain float NanoVDB grid (nanovdb_convert without quantisation)",
                ));
            }
            _ => {
                return Err(unsupported(
                    format!("grid {name:?} holds {} values, not float density", type_name(gtype)),
                    "name a float grid such as \"density\"",
                ));
            }
        }
        let class = match class {
            0 => GridClass::Unknown,
            1 => GridClass::LevelSet,
            2 => GridClass::FogVolume,
            c => GridClass::Other(format!("NanoVDB grid class {c}")),
        };
        cur.pos = GRID_DATA + 24;
        let root_off = cur.i64("the root's offset")?;
        let root = usize::try_from(root_off)
            .ok()
            .and_then(|o| o.checked_add(GRID_DATA))
            .filter(|&r| r.checked_add(ROOT_DATA).is_some_and(|end| end <= buf.len()));
        let root =
            root.ok_or_else(|| cur.err(GRID_DATA + 24, format!("root offset {root_off} lies outside the grid")))?;
        let mut walk = Walk { cur, background: 0.0, leaves: Vec::new(), tiles: Vec::new(), uppers: 0, lowers: 0 };
        walk.root(root)?;
        Ok(SparseGrid {
            name,
            class,
            background: walk.background,
            map: IndexMap { scale, translation },
            leaves: walk.leaves,
            tiles: walk.tiles,
        })
    }
}

struct Walk<'a> {
    cur: Cursor<'a>,
    background: f32,
    leaves: Vec<Leaf>,
    tiles: Vec<Tile>,
    uppers: usize,
    lowers: usize,
}

impl<'a> Walk<'a> {
    fn at(&mut self, pos: usize) -> &mut Cursor<'a> {
        self.cur.pos = pos;
        &mut self.cur
    }

    /// The node `offset` bytes from `from`, which must be followed by `size` bytes.
    fn child(&self, from: usize, offset: i64, size: usize, what: &str) -> Result<usize, VdbError> {
        let pos = usize::try_from(offset).ok().filter(|&o| o > 0).and_then(|o| from.checked_add(o));
        pos.filter(|p| p.checked_add(size).is_some_and(|end| end <= self.cur.bytes.len()))
            .ok_or_else(|| self.cur.err(from, format!("{what} at offset {offset} lies outside the grid")))
    }

    fn keep_tile(&mut self, t: Tile) {
        if t.active || t.value != self.background {
            self.tiles.push(t);
        }
    }

    fn root(&mut self, r: usize) -> Result<(), VdbError> {
        let table = self.at(r + 24).u32("the root's table size")? as usize;
        self.background = self.cur.f32("the background value")?;
        if table > (self.cur.bytes.len() - r - ROOT_DATA) / ROOT_TILE {
            return Err(self.cur.err(r + 24, format!("{table} root tiles do not fit in the grid")));
        }
        for k in 0..table {
            let t = r + ROOT_DATA + ROOT_TILE * k;
            let key = self.at(t).u64("a root key")?;
            let child = self.cur.i64("a root child offset")?;
            let state = self.cur.u32("a root tile state")?;
            let value = self.cur.f32("a root tile value")?;
            // Keys pack the origin's coordinates, shifted right by 12, in 21 bits each.
            let coord = |shift: u32| (((key >> shift) & 0x1f_ffff) << 12) as u32 as i32;
            let origin = IVec3::new(coord(42), coord(21), coord(0));
            if origin.max_element() > i32::MAX - 4095 {
                return Err(self
                    .cur
                    .err(t, format!("root key {key:#x} gives origin {origin} at the edge of the index range")));
            }
            if child == 0 {
                self.keep_tile(Tile { origin, size: 4096, value, active: state != 0 });
            } else {
                let u = self.child(r, child, UPPER, "an upper node")?;
                self.internal(u, origin, 5)?;
            }
        }
        Ok(())
    }

    fn internal(&mut self, node: usize, origin: IVec3, log2: u32) -> Result<(), VdbError> {
        let (count, limit) = if log2 == 5 { (&mut self.uppers, UPPER) } else { (&mut self.lowers, LOWER) };
        *count += 1;
        // Shared children in a corrupt file would otherwise multiply the work.
        if *count > self.cur.bytes.len() / limit {
            return Err(self
                .cur
                .err(node, "more internal nodes visited than the grid can hold (child offsets repeat)"));
        }
        let n = 1usize << (3 * log2);
        let words = n / 64;
        let mask_at = |k: usize| node + 32 + k * 8 * words;
        let read_mask = |cur: &mut Cursor<'_>, at: usize| -> Result<Vec<u64>, VdbError> {
            cur.pos = at;
            (0..words).map(|_| cur.u64("a node mask")).collect()
        };
        let value_mask = read_mask(&mut self.cur, mask_at(0))?;
        let child_mask = read_mask(&mut self.cur, mask_at(1))?;
        let table = mask_at(2) + 32;
        let child_log2 = if log2 == 5 { 7 } else { 3 };
        let dim = (1usize << log2) - 1;
        for i in 0..n {
            let local =
                IVec3::new((i >> (2 * log2)) as i32, ((i >> log2) & dim) as i32, (i & dim) as i32) << child_log2;
            let bit = |m: &[u64]| m[i >> 6] >> (i & 63) & 1 == 1;
            let entry = table + 8 * i;
            if bit(&child_mask) {
                let off = self.at(entry).i64("a child offset")?;
                if log2 == 5 {
                    let l = self.child(node, off, LOWER, "a lower node")?;
                    self.internal(l, origin + local, 4)?;
                } else {
                    let f = self.child(node, off, LEAF, "a leaf")?;
                    self.leaf(f, origin + local)?;
                }
            } else {
                let value = self.at(entry).f32("a tile value")?;
                self.keep_tile(Tile { origin: origin + local, size: 1 << child_log2, value, active: bit(&value_mask) });
            }
        }
        Ok(())
    }

    fn leaf(&mut self, f: usize, origin: IVec3) -> Result<(), VdbError> {
        if self.leaves.len() >= (self.cur.bytes.len() / LEAF).min(MAX_LEAVES) {
            return Err(self.cur.err(f, "more leaves visited than the grid can hold (child offsets repeat)"));
        }
        let mut active = [0u64; 8];
        self.cur.pos = f + 16;
        for w in &mut active {
            *w = self.cur.u64("a leaf mask")?;
        }
        self.cur.pos = f + 96;
        let raw = self.cur.take(512 * 4, "leaf values")?;
        let values = raw.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        self.leaves.push(Leaf { origin, active, values });
        Ok(())
    }
}

//! Mitsuba 3 `.vol` grid files.
//!
//! Little-endian: the bytes `VOL`, u8 version 3, i32 encoding (1 = float32), i32 `xres`,
//! `yres`, `zres`, i32 channels, six f32 of bounding box (informational: placement comes from
//! the scene), then the data with x fastest:
//! `data[((z·yres + y)·xres + x)·channels + c]`.

use std::path::{Path, PathBuf};

use glam::{UVec3, Vec3};
use thiserror::Error;

/// A `.vol` file that cannot be read or written.
#[derive(Debug, Error)]
pub enum VolError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file's contents are not a valid float32 `.vol` grid.
    #[error("{path}: byte {offset}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// Byte offset of the problem.
        offset: usize,
        /// What was found and what was expected.
        reason: String,
    },
}

/// A grid as stored in a `.vol` file.
#[derive(Clone, Debug, PartialEq)]
pub struct VolGrid {
    /// Cells along x, y, z.
    pub dims: UVec3,
    /// Values per cell.
    pub channels: u32,
    /// The stored bounding box (min, max); informational.
    pub bbox: (Vec3, Vec3),
    /// `data[((z·yres + y)·xres + x)·channels + c]`.
    pub data: Vec<f32>,
}

const HEADER: usize = 48;

impl VolGrid {
    /// Parses `.vol` bytes; `path` is only used in errors.
    pub fn parse(bytes: &[u8], path: &Path) -> Result<Self, VolError> {
        let err = |offset: usize, reason: String| VolError::Format { path: path.to_owned(), offset, reason };
        if bytes.len() < HEADER {
            return Err(err(bytes.len(), format!("file is {} bytes, shorter than the 48-byte header", bytes.len())));
        }
        if &bytes[0..3] != b"VOL" {
            return Err(err(0, format!("starts with {:?}, expected the bytes \"VOL\"", &bytes[0..3])));
        }
        if bytes[3] != 3 {
            return Err(err(3, format!("version {}, only version 3 is supported", bytes[3])));
        }
        let i32_at = |o: usize| i32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        let f32_at = |o: usize| f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        let encoding = i32_at(4);
        if encoding != 1 {
            return Err(err(4, format!("encoding {encoding}, only 1 (float32) is supported")));
        }
        let mut d = [0u32; 4];
        for (k, name) in ["xres", "yres", "zres", "channels"].iter().enumerate() {
            let v = i32_at(8 + 4 * k);
            if !(1..=1 << 16).contains(&v) {
                return Err(err(8 + 4 * k, format!("{name} = {v}, expected 1..=65536")));
            }
            d[k] = v as u32;
        }
        let bbox = (Vec3::new(f32_at(24), f32_at(28), f32_at(32)), Vec3::new(f32_at(36), f32_at(40), f32_at(44)));
        let count = d[0] as u64 * d[1] as u64 * d[2] as u64 * d[3] as u64;
        let expected = HEADER as u64 + 4 * count;
        if bytes.len() as u64 != expected {
            return Err(err(
                HEADER,
                format!(
                    "{} bytes of data for {}×{}×{}×{} float32 values, expected {}",
                    bytes.len() - HEADER,
                    d[0],
                    d[1],
                    d[2],
                    d[3],
                    expected - HEADER as u64
                ),
            ));
        }
        let data: Vec<f32> =
            bytes[HEADER..].chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(err(HEADER + 4 * i, format!("value {} is not finite", data[i])));
        }
        Ok(Self { dims: UVec3::new(d[0], d[1], d[2]), channels: d[3], bbox, data })
    }

    /// Reads a `.vol` file.
    pub fn read(path: &Path) -> Result<Self, VolError> {
        let bytes = std::fs::read(path).map_err(|source| VolError::Io { path: path.to_owned(), source })?;
        Self::parse(&bytes, path)
    }

    /// The file's bytes.
    #[must_use]
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER + 4 * self.data.len());
        out.extend_from_slice(b"VOL");
        out.push(3);
        out.extend_from_slice(&1i32.to_le_bytes());
        for v in [self.dims.x, self.dims.y, self.dims.z, self.channels] {
            out.extend_from_slice(&(v as i32).to_le_bytes());
        }
        for v in self.bbox.0.to_array().into_iter().chain(self.bbox.1.to_array()) {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for v in &self.data {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// Channel `c` of every cell, x fastest.
    #[must_use]
    pub fn channel(&self, c: u32) -> Vec<f32> {
        self.data.iter().skip(c as usize).step_by(self.channels as usize).copied().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let g = VolGrid {
            dims: UVec3::new(2, 3, 4),
            channels: 1,
            bbox: (Vec3::ZERO, Vec3::ONE),
            data: (0..24).map(|i| i as f32).collect(),
        };
        let bytes = g.to_bytes();
        let p = Path::new("t.vol");
        assert_eq!(VolGrid::parse(&bytes, p).unwrap(), g);
        let e = VolGrid::parse(&bytes[..bytes.len() - 4], p).unwrap_err().to_string();
        assert!(e.contains("t.vol") && e.contains("expected 96"), "{e}");
        let mut bad = bytes.clone();
        bad[4] = 2;
        assert!(VolGrid::parse(&bad, p).unwrap_err().to_string().contains("encoding 2"));
    }
}

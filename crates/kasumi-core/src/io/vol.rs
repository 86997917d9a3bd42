//! Mitsuba 3 `.vol` grid files.
//!
//! Little-endian: the bytes `VOL`, u8 version 3, i32 encoding (1 = float32), i32 `xres`,
//! `yres`, `zres`, i32 channels, six f32 of bounding box (informational: placement comes from
//! the scene), then the data with x fastest:
//! `data[((z·yres + y)·xres + x)·channels + c]`.

use std::path::{Path, PathBuf};

use glam::{UVec3, Vec3};
use thiserror::Error;

use super::input;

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

/// The fixed part of a `.vol` file: cell counts, channels and the stored box.
struct Header {
    dims: [u32; 4],
    bbox: (Vec3, Vec3),
}

impl Header {
    /// Total file length the header implies, in bytes (checked: no wrap-around).
    fn file_len(&self) -> Option<u64> {
        let count = self.dims.iter().try_fold(1u64, |acc, &d| acc.checked_mul(u64::from(d)))?;
        count.checked_mul(4)?.checked_add(HEADER as u64)
    }

    /// Parses the first 48 bytes (`head` must hold at least 48, or fewer when the file is
    /// shorter, which is an error).
    fn parse(head: &[u8], file_len: u64, path: &Path) -> Result<Self, VolError> {
        let err = |offset: usize, reason: String| VolError::Format { path: path.to_owned(), offset, reason };
        if head.len() < HEADER {
            return Err(err(head.len(), format!("file is {file_len} bytes, shorter than the 48-byte header")));
        }
        if &head[0..3] != b"VOL" {
            // Hex, and only the first 8 bytes: the file may be anything, and its bytes as text
            // could be long or hold control characters that mangle the terminal.
            let hex: Vec<String> = head[..8].iter().map(|b| format!("{b:02x}")).collect();
            return Err(err(
                0,
                format!("starts with the bytes {}, expected 56 4f 4c (\"VOL\"): not a .vol file", hex.join(" ")),
            ));
        }
        if head[3] != 3 {
            return Err(err(3, format!("version {}, only version 3 is supported", head[3])));
        }
        let i32_at = |o: usize| i32::from_le_bytes([head[o], head[o + 1], head[o + 2], head[o + 3]]);
        let f32_at = |o: usize| f32::from_le_bytes([head[o], head[o + 1], head[o + 2], head[o + 3]]);
        let encoding = i32_at(4);
        if encoding != 1 {
            return Err(err(4, format!("encoding {encoding}, only 1 (float32) is supported")));
        }
        let mut dims = [0u32; 4];
        for (k, name) in ["xres", "yres", "zres", "channels"].iter().enumerate() {
            let v = i32_at(8 + 4 * k);
            if !(1..=1 << 16).contains(&v) {
                return Err(err(8 + 4 * k, format!("{name} = {v}, expected 1..=65536")));
            }
            dims[k] = v as u32;
        }
        let bbox = (Vec3::new(f32_at(24), f32_at(28), f32_at(32)), Vec3::new(f32_at(36), f32_at(40), f32_at(44)));
        let header = Self { dims, bbox };
        let d = dims;
        match header.file_len() {
            Some(expected) if expected == file_len => Ok(header),
            expected => Err(err(
                HEADER,
                format!(
                    "{} bytes of data for {}×{}×{}×{} float32 values, expected {}",
                    file_len.saturating_sub(HEADER as u64),
                    d[0],
                    d[1],
                    d[2],
                    d[3],
                    expected.map_or_else(|| "more than 2^64".to_owned(), |e| (e - HEADER as u64).to_string())
                ),
            )),
        }
    }
}

impl VolGrid {
    /// Parses `.vol` bytes; `path` is only used in errors.
    pub fn parse(bytes: &[u8], path: &Path) -> Result<Self, VolError> {
        let header = Header::parse(bytes, bytes.len() as u64, path)?;
        Self::from_body(header, &bytes[HEADER..], path)
    }

    fn from_body(header: Header, body: &[u8], path: &Path) -> Result<Self, VolError> {
        let data: Vec<f32> = body.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(VolError::Format {
                path: path.to_owned(),
                offset: HEADER + 4 * i,
                reason: format!("value {} is not finite", data[i]),
            });
        }
        let d = header.dims;
        Ok(Self { dims: UVec3::new(d[0], d[1], d[2]), channels: d[3], bbox: header.bbox, data })
    }

    /// Reads a `.vol` file. Only regular files are read (a FIFO, a device such as
    /// `/dev/zero` or a directory is refused before it is opened), and the header's cell
    /// counts are checked against the file's length before the body is read, so a bad file
    /// costs at most its own length in memory.
    pub fn read(path: &Path) -> Result<Self, VolError> {
        let io = |source: std::io::Error| VolError::Io { path: path.to_owned(), source };
        let (mut file, len) = input::open_regular(path, ".vol").map_err(io)?;
        let head = input::read_exactly(&mut file, len.min(HEADER as u64)).map_err(io)?;
        let header = Header::parse(&head, len, path)?;
        let body = input::read_exactly(&mut file, len - HEADER as u64).map_err(io)?;
        Self::from_body(header, &body, path)
    }

    /// Byte offset in the file of channel `c` of cell `cell` (x-fastest index), for messages.
    #[must_use]
    pub fn value_offset(&self, cell: usize, c: u32) -> usize {
        HEADER + 4 * (cell * self.channels as usize + c as usize)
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
        // Sizes whose product overflows 32 bits are not reported as "expected 0 bytes".
        let mut big = bytes.clone();
        for k in 0..4 {
            big[8 + 4 * k..12 + 4 * k].copy_from_slice(&65536i32.to_le_bytes());
        }
        let e = VolGrid::parse(&big, p).unwrap_err().to_string();
        assert!(e.contains("expected more than 2^64"), "{e}");
        // A file of another kind: its first 8 bytes in hex, never its text.
        let mut html = b"\x1b[2J<html><body>".to_vec();
        html.resize(bytes.len(), b' ');
        let e = VolGrid::parse(&html, p).unwrap_err().to_string();
        assert!(e.contains("t.vol: byte 0: starts with the bytes 1b 5b 32 4a 3c 68 74 6d, expected 56 4f 4c"), "{e}");
        assert!(!e.contains("html") && !e.contains('\x1b'), "{e}");
    }

    #[test]
    fn read_refuses_what_is_not_a_regular_file_and_wrong_lengths() {
        let e = VolGrid::read(Path::new("/dev/zero")).unwrap_err().to_string();
        assert!(e.contains("/dev/zero") && e.contains("character device"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("g.vol");
        let g = VolGrid { dims: UVec3::new(2, 2, 2), channels: 1, bbox: (Vec3::ZERO, Vec3::ONE), data: vec![1.0; 8] };
        let mut bytes = g.to_bytes();
        std::fs::write(&p, &bytes).unwrap();
        assert_eq!(VolGrid::read(&p).unwrap(), g);
        bytes.extend_from_slice(&[0; 4]);
        std::fs::write(&p, &bytes).unwrap();
        let e = VolGrid::read(&p).unwrap_err().to_string();
        assert!(e.contains("36 bytes of data") && e.contains("expected 32"), "{e}");
        std::fs::write(&p, &bytes[..20]).unwrap();
        let e = VolGrid::read(&p).unwrap_err().to_string();
        assert!(e.contains("shorter than the 48-byte header"), "{e}");
    }
}

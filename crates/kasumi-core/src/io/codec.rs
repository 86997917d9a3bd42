//! Decompressors for the chunks of `.vdb` and `.nvdb` files: zlib and Blosc 1 (LZ4 or zlib
//! inside, with byte shuffling).
//!
//! Every function is told how many bytes the chunk must expand to and never produces (or
//! allocates) more, so a corrupt size field cannot make it exhaust memory. Errors are short
//! descriptions; the caller adds the file and the byte offset.

use std::io::Read;

/// Inflates the zlib stream `src`, which must expand to exactly `expected` bytes.
pub(crate) fn unzip(src: &[u8], expected: usize) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(expected);
    // One byte more than expected tells "too long" from "exactly right".
    flate2::read::ZlibDecoder::new(src)
        .take(expected as u64 + 1)
        .read_to_end(&mut out)
        .map_err(|e| format!("the zlib data is corrupt ({e})"))?;
    if out.len() != expected {
        return Err(format!("the zlib data expands to {} bytes, expected {expected}", out.len()));
    }
    Ok(out)
}

/// The Blosc header flags (c-blosc 1.x `blosc.h`).
const DOSHUFFLE: u8 = 0x1;
const MEMCPYED: u8 = 0x2;
const DOBITSHUFFLE: u8 = 0x4;
const DONT_SPLIT: u8 = 0x10;
/// Blosc splits a block into `typesize` streams only for small types and large blocks.
const MAX_SPLITS: usize = 16;
const MIN_BUFFERSIZE: usize = 128;
const BLOSC_HEADER: usize = 16;

fn u32_at(b: &[u8], o: usize) -> Result<u32, String> {
    b.get(o..o + 4)
        .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
        .ok_or_else(|| format!("the Blosc chunk ends at byte {} inside a 4-byte field at {o}", b.len()))
}

/// Decompresses one Blosc 1 chunk (`src` starts at its header) that must expand to
/// `expected` bytes. LZ4 (also LZ4HC, same format) and zlib are supported; BloscLZ, Snappy,
/// Zstd and bit-shuffling are refused with a message naming them.
pub(crate) fn blosc(src: &[u8], expected: usize) -> Result<Vec<u8>, String> {
    if src.len() < BLOSC_HEADER {
        return Err(format!("a Blosc chunk needs a 16-byte header, {} bytes are left", src.len()));
    }
    let (version, flags, typesize) = (src[0], src[2], src[3] as usize);
    if !(1..=2).contains(&version) {
        return Err(format!("Blosc format version {version}, expected 1 or 2 (Blosc 1.x)"));
    }
    let nbytes = u32_at(src, 4)? as usize;
    let blocksize = u32_at(src, 8)? as usize;
    let cbytes = u32_at(src, 12)? as usize;
    if nbytes != expected {
        return Err(format!("the Blosc chunk holds {nbytes} bytes, expected {expected}"));
    }
    if cbytes > src.len() || cbytes < BLOSC_HEADER {
        return Err(format!("the Blosc chunk claims {cbytes} compressed bytes, {} are present", src.len()));
    }
    let src = &src[..cbytes];
    // No codec here expands data more than about 1000 times: a larger claim is corruption,
    // refused before anything is allocated for it.
    if nbytes > cbytes.saturating_mul(1100) {
        return Err(format!("the Blosc chunk claims {nbytes} bytes from {cbytes}, more than any codec expands"));
    }
    if nbytes == 0 {
        return Ok(Vec::new());
    }
    if flags & MEMCPYED != 0 {
        return match src.get(BLOSC_HEADER..BLOSC_HEADER + nbytes) {
            Some(raw) => Ok(raw.to_vec()),
            None => Err(format!("the stored (uncompressed) Blosc chunk is shorter than its {nbytes} bytes")),
        };
    }
    let codec = flags >> 5;
    let name = match codec {
        0 => "BloscLZ",
        1 => "LZ4",
        2 => "Snappy",
        3 => "zlib",
        4 => "Zstd",
        _ => "an unknown codec",
    };
    if codec != 1 && codec != 3 {
        return Err(format!(
            "the Blosc chunk is compressed with {name}, which kasumi does not decode (it reads Blosc with \
             LZ4 or zlib): re-save the file with zip or Blosc-LZ4 compression"
        ));
    }
    if flags & DOBITSHUFFLE != 0 && typesize > 1 {
        return Err("the Blosc chunk is bit-shuffled, which kasumi does not decode: re-save it with byte \
                    shuffling or zip compression"
            .to_owned());
    }
    if typesize == 0 || blocksize == 0 {
        return Err(format!("Blosc typesize {typesize} and blocksize {blocksize} must both be ≥ 1"));
    }
    let nblocks = nbytes.div_ceil(blocksize);
    let starts_end = BLOSC_HEADER + 4 * nblocks;
    if starts_end > cbytes {
        return Err(format!("the Blosc chunk's {nblocks} block offsets do not fit in its {cbytes} bytes"));
    }
    let leftover = nbytes % blocksize;
    let mut out = Vec::with_capacity(nbytes);
    let mut tmp = Vec::new();
    for j in 0..nblocks {
        let last_partial = j == nblocks - 1 && leftover != 0;
        let bsize = if last_partial { leftover } else { blocksize };
        let mut pos = u32_at(src, BLOSC_HEADER + 4 * j)? as usize;
        let nsplits =
            if flags & DONT_SPLIT == 0 && typesize <= MAX_SPLITS && bsize / typesize >= MIN_BUFFERSIZE && !last_partial
            {
                typesize
            } else {
                1
            };
        let neblock = bsize / nsplits;
        tmp.clear();
        tmp.resize(bsize, 0);
        for s in 0..nsplits {
            let cb = u32_at(src, pos)? as usize;
            pos += 4;
            let part = src
                .get(pos..pos.saturating_add(cb))
                .ok_or_else(|| format!("Blosc block {j} claims {cb} bytes past the chunk's end"))?;
            let dst = &mut tmp[s * neblock..(s + 1) * neblock];
            if cb == neblock {
                dst.copy_from_slice(part);
            } else if codec == 1 {
                let n = lz4_flex::block::decompress_into(part, dst)
                    .map_err(|e| format!("Blosc block {j} has corrupt LZ4 data ({e})"))?;
                if n != neblock {
                    return Err(format!("Blosc block {j} expands to {n} bytes, expected {neblock}"));
                }
            } else {
                dst.copy_from_slice(&unzip(part, neblock).map_err(|e| format!("Blosc block {j}: {e}"))?);
            }
            pos += cb;
        }
        if flags & DOSHUFFLE != 0 && typesize > 1 {
            // Shuffled: byte k of every element is stored together (all first bytes, then all
            // second bytes, …); bytes past the last whole element are stored as they are.
            let n = bsize / typesize;
            let start = out.len();
            out.resize(start + bsize, 0);
            let dst = &mut out[start..];
            for i in 0..n {
                for k in 0..typesize {
                    dst[i * typesize + k] = tmp[k * n + i];
                }
            }
            dst[n * typesize..].copy_from_slice(&tmp[n * typesize..]);
        } else {
            out.extend_from_slice(&tmp);
        }
    }
    Ok(out)
}

/// Compresses `data` as one Blosc 1 chunk with LZ4 and byte shuffling, as OpenVDB and
/// NanoVDB write them; for tests of the reader.
#[cfg(test)]
pub(crate) fn blosc_lz4_for_tests(data: &[u8], typesize: usize, blocksize: usize) -> Vec<u8> {
    let mut out = vec![2u8, 1, DOSHUFFLE | (1 << 5), typesize as u8];
    out.extend_from_slice(&(data.len() as u32).to_le_bytes());
    out.extend_from_slice(&(blocksize as u32).to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    let blocks: Vec<&[u8]> = data.chunks(blocksize).collect();
    let starts = out.len();
    out.resize(starts + 4 * blocks.len(), 0);
    for (j, block) in blocks.iter().enumerate() {
        let at = out.len() as u32;
        out[starts + 4 * j..starts + 4 * j + 4].copy_from_slice(&at.to_le_bytes());
        let n = block.len() / typesize;
        let mut shuffled = block.to_vec();
        for i in 0..n {
            for k in 0..typesize {
                shuffled[k * n + i] = block[i * typesize + k];
            }
        }
        let last_partial = block.len() < blocksize;
        let nsplits = if typesize <= MAX_SPLITS && block.len() / typesize >= MIN_BUFFERSIZE && !last_partial {
            typesize
        } else {
            1
        };
        for part in shuffled.chunks(block.len() / nsplits) {
            let c = lz4_flex::block::compress(part);
            let stored = if c.len() >= part.len() { part.to_vec() } else { c };
            out.extend_from_slice(&(stored.len() as u32).to_le_bytes());
            out.extend_from_slice(&stored);
        }
    }
    let cbytes = out.len() as u32;
    out[12..16].copy_from_slice(&cbytes.to_le_bytes());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blosc_round_trip_and_corruption() {
        let data: Vec<u8> = (0..10_000u32).flat_map(|i| ((i / 7) as f32).to_le_bytes()).collect();
        for blocksize in [4096, 1 << 16, 1000] {
            let c = blosc_lz4_for_tests(&data, 4, blocksize);
            assert!(c.len() < data.len());
            assert_eq!(blosc(&c, data.len()).unwrap(), data, "blocksize {blocksize}");
            for cut in [0, 10, 16, 40, c.len() / 2, c.len() - 1] {
                assert!(blosc(&c[..cut], data.len()).is_err(), "cut at {cut}");
            }
            for i in (0..c.len()).step_by(97) {
                let mut bad = c.clone();
                bad[i] ^= 0x5a;
                // Must not panic; the result may be an error or (for data bytes) other data.
                let _ = blosc(&bad, data.len());
            }
        }
        let mut zstd = blosc_lz4_for_tests(&data, 4, 4096);
        zstd[2] = DOSHUFFLE | (4 << 5);
        assert!(blosc(&zstd, data.len()).unwrap_err().contains("Zstd"));
        assert!(blosc(&blosc_lz4_for_tests(&data, 4, 4096), 12).unwrap_err().contains("expected 12"));
    }

    #[test]
    fn unzip_checks_the_length() {
        use std::io::Write;
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        z.write_all(&[7u8; 1000]).unwrap();
        let z = z.finish().unwrap();
        assert_eq!(unzip(&z, 1000).unwrap(), vec![7u8; 1000]);
        assert!(unzip(&z, 999).unwrap_err().contains("expected 999"));
        assert!(unzip(&z, 1001).is_err());
        assert!(unzip(&z[..z.len() / 2], 1000).is_err());
    }
}

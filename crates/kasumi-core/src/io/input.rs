//! Bounded reading of input files, shared by every loader (`.vol`, `.vdb`, `.nvdb`, scene files).
//!
//! A path handed to a loader may name something that is not a file: a FIFO (opening it for
//! reading blocks until a writer appears), a character device such as `/dev/zero` (endless
//! bytes), or a directory. [`open_regular`] refuses those *before* opening them, from their
//! metadata, so a loader never blocks or reads without end. The loaders then check what the
//! header says against the file's real length before they read the body, and read through
//! [`std::io::Read::take`] so no more than that length is ever read, whatever the file does
//! while it is being read.
//!
//! The errors are plain [`std::io::Error`]s whose message says what the path is and what to
//! give instead; each loader wraps them in its own error type, which names the file.

use std::fs::File;
use std::io::{self, Read};
use std::path::Path;

/// What kind of thing a path names, in words, for messages.
fn kind_of(meta: &std::fs::Metadata) -> &'static str {
    let t = meta.file_type();
    if t.is_dir() {
        return "a directory";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO (named pipe)";
        }
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    "not a regular file"
}

/// Opens `path` for reading if it is a regular file (symbolic links are followed), and
/// returns it with its length in bytes. Anything else is refused without being opened.
pub fn open_regular(path: &Path, what: &str) -> io::Result<(File, u64)> {
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("is {}, not a regular file: give the path of a {what} file", kind_of(&meta)),
        ));
    }
    let file = File::open(path)?;
    // The path may have been replaced between the two calls; check what was opened.
    let meta = file.metadata()?;
    if !meta.is_file() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("is {}, not a regular file: give the path of a {what} file", kind_of(&meta)),
        ));
    }
    Ok((file, meta.len()))
}

/// Reads exactly `len` bytes from `reader` (no more: the read goes through `take`), failing
/// with `UnexpectedEof` when fewer arrive (the file shrank while being read).
pub fn read_exactly(reader: &mut impl Read, len: u64) -> io::Result<Vec<u8>> {
    let cap = usize::try_from(len).map_err(|_| too_large(len, usize::MAX as u64))?;
    let mut out = Vec::with_capacity(cap);
    reader.take(len).read_to_end(&mut out)?;
    if out.len() as u64 != len {
        return Err(io::Error::new(
            io::ErrorKind::UnexpectedEof,
            format!("the file ended after {} of {len} bytes (was it truncated while being read?)", out.len()),
        ));
    }
    Ok(out)
}

fn too_large(len: u64, max: u64) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidData,
        format!("is {len} bytes, more than the {max} bytes this loader accepts: is it the right file?"),
    )
}

/// Reads a whole regular file of at most `max` bytes (larger files are refused before any
/// of their content is read).
pub fn read_bounded(path: &Path, what: &str, max: u64) -> io::Result<Vec<u8>> {
    let (mut file, len) = open_regular(path, what)?;
    if len > max {
        return Err(too_large(len, max));
    }
    read_exactly(&mut file, len)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_devices_directories_and_large_files() {
        let e = read_bounded(Path::new("/dev/zero"), ".vol", 1 << 20).unwrap_err().to_string();
        assert!(e.contains("character device"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let e = read_bounded(dir.path(), "scene", 1 << 20).unwrap_err().to_string();
        assert!(e.contains("a directory"), "{e}");
        let p = dir.path().join("f");
        std::fs::write(&p, [1u8; 100]).unwrap();
        assert_eq!(read_bounded(&p, "x", 100).unwrap().len(), 100);
        let e = read_bounded(&p, "x", 99).unwrap_err().to_string();
        assert!(e.contains("100 bytes") && e.contains("99"), "{e}");
    }
}

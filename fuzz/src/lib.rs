//! Helpers shared by the fuzz targets in `fuzz_targets/`.

use std::path::{Path, PathBuf};

use kasumi_core::io::vdb::{self, LoadOptions};

/// Largest dense box a fuzzed `.vdb` / `.nvdb` grid is expanded to (64³). The loader's
/// default (2²⁷ cells, 512 MiB) is legitimate but would spend most of each run filling
/// memory; the code paths are the same at any limit.
pub const FUZZ_MAX_CELLS: u64 = 1 << 16;

/// A scratch file for one fuzz process, in `/dev/shm` where it exists (no disk I/O per run).
/// The readers the CLI uses take a path (they check that it names a regular file before
/// reading it), so each input goes through a file, as it does in the CLI.
pub fn scratch_path(target: &str) -> PathBuf {
    let dir = Path::new("/dev/shm");
    let dir = if dir.is_dir() { dir.to_owned() } else { std::env::temp_dir() };
    dir.join(format!("kasumi-fuzz-{target}-{}", std::process::id()))
}

/// Writes `data` to `path`, runs `f` on the path, then removes the file so a run leaves
/// nothing behind (except the input of a crash, which the fuzzer saves anyway).
pub fn with_file<T>(path: &Path, data: &[u8], f: impl FnOnce(&Path) -> T) -> Option<T> {
    std::fs::write(path, data).ok()?;
    let out = f(path);
    let _ = std::fs::remove_file(path);
    Some(out)
}

/// Loads the file at `path` one of the ways a scene's `Vdb` grid source can: the only grid
/// (level sets converted to fog) or, with `named`, `density` with a `temperature` grid. The
/// targets pick by the input's length, so each input costs one load and mutations reach
/// both. Errors are expected for most inputs; only panics, hangs and unbounded memory are
/// failures.
pub fn load_grids(path: &Path, named: bool) {
    let options = LoadOptions { max_cells: FUZZ_MAX_CELLS, ..LoadOptions::default() };
    if named {
        let options = LoadOptions { level_set_width: Some(0.5), ..options };
        let _ = vdb::load_density(path, Some("density"), Some("temperature"), &options);
    } else if let Ok(d) = vdb::load_density(path, None, None, &LoadOptions { fog_from_level_set: true, ..options }) {
        // The numbers a scene builds its volume from.
        let _ = (d.map.to_world(d.world_min), d.active_voxels, d.density.len());
    }
}

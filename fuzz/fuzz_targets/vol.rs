//! Mitsuba `.vol` files through `VolGrid::parse` (bytes) and `VolGrid::read` (the path a
//! scene's `Vol` grid source reads), then the channel accessors a scene uses.
#![no_main]

use std::path::{Path, PathBuf};
use std::sync::LazyLock;

use kasumi_core::io::vol::VolGrid;
use libfuzzer_sys::fuzz_target;

static PATH: LazyLock<PathBuf> = LazyLock::new(|| kasumi_fuzz::scratch_path("vol"));

fuzz_target!(|data: &[u8]| {
    let parsed = VolGrid::parse(data, Path::new("fuzz.vol"));
    let read = kasumi_fuzz::with_file(&PATH, data, VolGrid::read);
    if let Ok(grid) = parsed {
        for c in 0..grid.channels.min(4) {
            let _ = (grid.channel(c), grid.value_offset(0, c));
        }
        let _ = grid.to_bytes();
    }
    drop(read);
});

//! NanoVDB `.nvdb` files through `kasumi_core::io::vdb::load_density` (which hands them to
//! `io::nanovdb`), the reader behind a scene's `Vdb` grid source.
#![no_main]

use std::path::PathBuf;
use std::sync::LazyLock;

use kasumi_core::io::vdb::{self, Format};
use libfuzzer_sys::fuzz_target;

static PATH: LazyLock<PathBuf> = LazyLock::new(|| kasumi_fuzz::scratch_path("nanovdb"));

fuzz_target!(|data: &[u8]| {
    // OpenVDB input belongs to the `vdb` target; anything else fails on its first bytes.
    if vdb::detect(data) != Some(Format::NanoVdb) {
        return;
    }
    kasumi_fuzz::with_file(&PATH, data, |p| kasumi_fuzz::load_grids(p, data.len() % 2 == 1));
});

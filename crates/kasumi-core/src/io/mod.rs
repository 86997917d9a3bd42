//! File formats of the core: `.vol` grids and rendered images (PNG, EXR).

pub mod image_io;
pub mod vol;

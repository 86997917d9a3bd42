//! File formats of the core: `.vol` grids.

pub mod vol;

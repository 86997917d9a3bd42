//! File formats of the core: `.vol`, OpenVDB `.vdb` and NanoVDB `.nvdb` grids, and rendered
//! images (PNG, EXR).

mod codec;
pub mod image_io;
pub mod input;
pub mod nanovdb;
pub mod vdb;
pub mod vol;

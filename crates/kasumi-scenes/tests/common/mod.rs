//! Scenes shared by the integration tests.

use std::path::Path;

use kasumi_core::Scene;
use kasumi_scenes::cloud::Params;

/// `assets/cloud.ron` (its camera, light and film) with `particles` particles on templates of
/// `resolution³`.
pub fn paper_cloud(particles: u32, resolution: u32) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/cloud.ron");
    let mut s = kasumi_scenes::file::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    s.grids.clear();
    s.materials.clear();
    s.volumes.clear();
    Params { particles, template_resolution: resolution, ..Params::default() }.append_to(&mut s).unwrap();
    s
}

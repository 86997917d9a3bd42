//! Every WGSL file in `shaders/` parses and validates with naga (no GPU needed).

use std::path::Path;

#[test]
fn every_shader_parses_and_validates() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut checked = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let path = entry.expect("readable shaders/ entry").path();
        if path.extension().is_none_or(|e| e != "wgsl") {
            continue;
        }
        let source = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let module = naga::front::wgsl::parse_str(&source)
            .unwrap_or_else(|e| panic!("{}", e.emit_to_string_with_path(&source, &path.display().to_string())));
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{}", e.emit_to_string_with_path(&source, &path.display().to_string())));
        checked.push(path);
    }
    assert!(checked.iter().any(|p| p.ends_with("splat.wgsl")), "shaders/splat.wgsl not found in {}", dir.display());
    // The viewer's display pass (crates/kasumi-viewer/src/gpu_view.rs).
    assert!(checked.iter().any(|p| p.ends_with("tonemap.wgsl")), "shaders/tonemap.wgsl not found in {}", dir.display());
}

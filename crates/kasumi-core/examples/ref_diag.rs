//! scratch
use kasumi_core::metrics::rel_l2;
use kasumi_core::progress::NoProgress;
use kasumi_core::reference::{ReferenceSettings, render};
use kasumi_core::test_scenes;
use kasumi_core::Image;
fn save(path: &str, img: &Image) { let v: Vec<f32> = img.pixels().iter().flat_map(|p| p.to_array()).collect(); std::fs::write(path, bytemuck::cast_slice(&v)).unwrap(); }
fn load(path: &str, w: u32, h: u32) -> Option<Image> { let b = std::fs::read(path).ok()?; let v: Vec<f32> = bytemuck::cast_slice(&b).to_vec(); Image::from_pixels(w, h, v.chunks(4).map(|c| glam::Vec4::from_slice(c)).collect()) }
fn main() {
    let tag = std::env::args().nth(1).unwrap();
    let size = 32;
    let d = ReferenceSettings::default();
    for (name, scene) in [("thin", test_scenes::thin_voxels(size, size)), ("phong", test_scenes::phong_sphere(size, size)), ("spheres", test_scenes::overlapping_spheres(size, size))] {
        let t = std::time::Instant::now();
        let base = render(&scene, &d, &NoProgress).unwrap();
        println!("{name} {tag} {:.2}s", t.elapsed().as_secs_f64());
        save(&format!("/tmp/ref_{name}_{tag}.bin"), &base);
        if let Some(o) = load(&format!("/tmp/ref_{name}_gl2.bin"), size, size) { println!("{name} {tag} vs gl2: {:.4}%", 100.0 * rel_l2(&base, &o).unwrap()); }
    }
}

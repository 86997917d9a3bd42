//! scratch (temporary)
use glam::Vec3;
use kasumi_core::Scene;
use kasumi_core::io::image_io::{ToneMap, write_png};
use kasumi_core::pipeline::{SplatSettings, render_splat};
use kasumi_core::scene::{Camera, Film, Light, Projection};
use kasumi_scenes::{cloud, explosion, lightning};
use std::path::Path;

fn base(pos: Vec3, target: Vec3, fov: f32) -> Scene {
    Scene {
        grids: vec![], materials: vec![], volumes: vec![], lights: vec![], ambient: Vec3::ZERO, background: Vec3::ZERO,
        camera: Camera { position: pos, target, up: Vec3::Y, projection: Projection::Perspective { fov_y_deg: fov } },
        film: Film { width: 250, height: 212, exposure: 0.0 },
    }
}

fn go(name: &str, s: &Scene) {
    let t = std::time::Instant::now();
    let (img, times) = render_splat(s, &SplatSettings::default()).unwrap();
    println!("{name}: {:?} total {:.2}s (wall {:.2})", times, times.total(), t.elapsed().as_secs_f64());
    write_png(Path::new(&format!("/tmp/ph/{name}.png")), &img, ToneMap { background: s.background, exposure: s.film.exposure }).unwrap();
}

#[test]
#[ignore]
fn scratch() {
    let which = std::env::var("WHICH").unwrap_or("cle".into());
    let n: u32 = std::env::var("N").ok().and_then(|v| v.parse().ok()).unwrap_or(75_290);
    let r: u32 = std::env::var("R").ok().and_then(|v| v.parse().ok()).unwrap_or(16);
    if which.contains('c') {
        let mut s = base(Vec3::new(0.0, 9.0, 40.0), Vec3::new(0.0, 13.0, 0.0), 24.0);
        s.lights.push(Light::Directional { direction: Vec3::new(-0.7, -0.55, -0.45).normalize(), irradiance: Vec3::new(30.0, 29.0, 27.0) });
        s.ambient = Vec3::new(0.25, 0.3, 0.4);
        s.background = Vec3::new(0.25, 0.4, 0.7);
        cloud::Params { particles: n, template_resolution: r, ..Default::default() }.append_to(&mut s).unwrap();
        println!("bounds {:?}", s.bounds());
        go("cloud", &s);
    }
    if which.contains('l') {
        let mut s = base(Vec3::new(0.0, 8.0, 45.0), Vec3::new(0.0, 8.5, 0.0), 28.0);
        s.ambient = Vec3::new(0.01, 0.012, 0.02);
        s.background = Vec3::new(0.01, 0.01, 0.02);
        cloud::Params { particles: n, template_resolution: r, ..Default::default() }.append_to(&mut s).unwrap();
        lightning::Params { point_lights: 6, ..Default::default() }.append_to(&mut s).unwrap();
        go("lightning", &s);
    }
    if which.contains('e') {
        let mut s = base(Vec3::new(0.0, 5.0, 30.0), Vec3::new(0.0, 5.0, 0.0), 40.0);
        s.background = Vec3::new(0.02, 0.02, 0.03);
        explosion::Params { particles: n.min(13_896), template_resolution: r, ..Default::default() }.append_to(&mut s).unwrap();
        println!("bounds {:?}", s.bounds());
        go("explosion", &s);
    }
}

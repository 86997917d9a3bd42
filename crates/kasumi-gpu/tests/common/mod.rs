//! Shared by the GPU tests: the device (fail in CI, skip elsewhere), test-scene and hand-made
//! streams, the CPU compositor as reference, and the image comparison that writes `-actual`/`-difference` PNGs.

#![allow(dead_code)]

use std::sync::{Mutex, OnceLock};

use glam::{Mat3, Quat, Vec3};
use kasumi_core::compositor::CpuCompositor;
use kasumi_core::light_pass::{self, LightPassSettings};
use kasumi_core::lit::LitScene;
use kasumi_core::scene::{Camera, Projection, View};
use kasumi_core::splat::{CellBasis, Compositing, Splat, SplatStream};
use kasumi_core::view_pass::ViewPass;
use kasumi_core::{Image, Scene};
use kasumi_gpu::{GpuContext, HeadlessRenderer};

/// The GPU, or `None` after [`kasumi_testkit::skip_or_fail`] (a failure under `CI=true`).
pub fn context() -> Option<GpuContext> {
    kasumi_testkit::gpu_context("GPU test")
}

/// One headless renderer shared by the tests of a binary (device creation is not free).
pub fn renderer() -> Option<&'static Mutex<HeadlessRenderer>> {
    static R: OnceLock<Option<Mutex<HeadlessRenderer>>> = OnceLock::new();
    R.get_or_init(|| context().map(|c| Mutex::new(HeadlessRenderer::new(c)))).as_ref()
}

/// Renders on the shared GPU; `None` when skipping.
pub fn gpu_render(view: &View, stream: &SplatStream, compositing: Compositing) -> Option<Image> {
    let r = renderer()?;
    let mut r = r.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    Some(r.render(view, stream, compositing).expect("GPU render"))
}

/// The CPU compositor's image of `stream`: the reference.
pub fn cpu_render(view: &View, stream: &SplatStream, compositing: Compositing) -> Image {
    let mut img = Image::new(view.width, view.height);
    CpuCompositor::default().composite(view, stream, compositing, &mut img);
    img
}

/// A test scene's view and its shaded, sorted splat stream (light pass, then view pass).
pub fn scene_stream(scene: &Scene) -> (View, SplatStream) {
    scene.validate().expect("test scenes are valid");
    let mut lit = LitScene::new(scene);
    light_pass::run(scene, &LightPassSettings::default(), &mut lit).expect("light pass");
    let view = scene.view();
    let mut stream = SplatStream::default();
    ViewPass::new().run(scene, &lit, &view, &mut stream);
    (view, stream)
}

/// Sorts the splats back to front along the view.
pub fn sort_back_to_front(view: &View, stream: &mut SplatStream) {
    let depth = |s: &Splat| (Vec3::from(s.centre) - view.position).dot(view.forward);
    stream.splats.sort_by(|a, b| depth(b).total_cmp(&depth(a)));
}

/// A perspective view from `eye` looking at the origin.
pub fn perspective(eye: Vec3, fov_y_deg: f32, width: u32, height: u32) -> View {
    Camera { position: eye, target: Vec3::ZERO, up: Vec3::Y, projection: Projection::Perspective { fov_y_deg } }
        .view(width, height)
}

/// An orthographic view from `eye` looking at the origin, `height` world units tall.
pub fn orthographic(eye: Vec3, height: f32, width: u32, h: u32) -> View {
    Camera { position: eye, target: Vec3::ZERO, up: Vec3::Y, projection: Projection::Orthographic { height } }
        .view(width, h)
}

/// A ball of `n³` cells of edge `cell` centred at `centre`, rotated by `rotation`, with a smooth
/// density falloff; `sigma(r)` and `colour(r)` at normalised radius `r` (cells with `r > 1` are
/// dropped). Appends one basis and its splats.
pub fn ball(
    stream: &mut SplatStream,
    n: u32,
    cell: f32,
    centre: Vec3,
    rotation: Quat,
    sigma: impl Fn(f32) -> f32,
    colour: impl Fn(f32, Vec3) -> Vec3,
) {
    let axes = Mat3::from_quat(rotation) * Mat3::from_diagonal(Vec3::splat(cell));
    let basis = stream.bases.len() as u32;
    stream.bases.push(CellBasis::from_cell_axes(axes));
    let half = n as f32 / 2.0;
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let u = (Vec3::new(i as f32, j as f32, k as f32) + 0.5 - half) / half;
                let r = u.length();
                if r > 1.0 {
                    continue;
                }
                let p = centre + axes * (u * half);
                stream.splats.push(Splat {
                    centre: p.into(),
                    basis,
                    sigma: sigma(r),
                    colour: colour(r, u).into(),
                    slope: 0,
                });
            }
        }
    }
}

/// FLIP mean and relL2 of `gpu` against `cpu`, within bounds
/// ([`kasumi_testkit::assert_images_close`]: a failure writes the `-actual`, `-expected` and
/// `-difference` images).
pub fn assert_close(name: &str, gpu: &Image, cpu: &Image, flip_max: f64, rel_max: f64) -> (f64, f64) {
    let (rel, flip) = kasumi_testkit::assert_images_close(name, gpu, cpu, rel_max, flip_max);
    (flip, rel)
}

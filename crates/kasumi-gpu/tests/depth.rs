//! The bring-your-own-device path with an engine's depth buffer. An opaque quad at z = 0 covers
//! the left half of the view; one cloud lies wholly behind it, one wholly in front, one beside
//! it: pixels of the hidden cloud show only the quad, everything else matches the render
//! without the hidden cloud composited over the quad. And a surface through a splat's centre
//! keeps exactly half of its kernel integral.

mod common;

#[path = "../../../examples/engine_embed/opaque.rs"]
mod opaque;

use common::*;
use glam::{Quat, Vec3, Vec4};
use kasumi_core::splat::{Compositing, SplatStream};
use kasumi_gpu::headless::read_back;
use kasumi_gpu::{EngineDepth, SplatRenderer, TargetDesc, clip_from_world};

fn cloud(stream: &mut SplatStream, centre: Vec3, colour: Vec3) {
    ball(stream, 10, 0.05, centre, Quat::from_rotation_y(0.3), |r| 12.0 * (1.0 - r * r), move |_, _| colour);
}

/// The engine's frame: its own colour target and depth buffer.
struct Frame {
    colour: wgpu::Texture,
    colour_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    format: wgpu::TextureFormat,
}

impl Frame {
    fn new(device: &wgpu::Device, view: &kasumi_core::scene::View, format: wgpu::TextureFormat) -> Self {
        let colour = opaque::target(device, view.width, view.height, format);
        let depth = opaque::target(device, view.width, view.height, opaque::DEPTH_FORMAT);
        let colour_view = colour.create_view(&wgpu::TextureViewDescriptor::default());
        let depth_view = depth.create_view(&wgpu::TextureViewDescriptor::default());
        Self { colour, colour_view, depth_view, format }
    }

    /// kasumi set up as an engine does: into this frame's format, reading its depth buffer.
    fn depth_tested(
        &self,
        engine: &kasumi_gpu::GpuContext,
        view: &kasumi_core::scene::View,
        clip: glam::Mat4,
        stream: &SplatStream,
    ) -> SplatRenderer {
        let desc = TargetDesc {
            format: self.format,
            blend: wgpu::BlendState::PREMULTIPLIED_ALPHA_BLENDING,
            engine_depth: true,
        };
        let mut kasumi = SplatRenderer::new(&engine.device, &desc);
        let depth_in = EngineDepth { view: &self.depth_view, clip_from_world: clip };
        kasumi.prepare(&engine.device, &engine.queue, view, Some(depth_in), stream).expect("prepare");
        kasumi
    }

    /// The engine's quad, then kasumi (if any) in the same encoder; the frame read back.
    fn draw(
        &self,
        engine: &kasumi_gpu::GpuContext,
        quad: &opaque::OpaqueQuad,
        kasumi: Option<&SplatRenderer>,
    ) -> kasumi_core::Image {
        let (device, queue) = (&engine.device, &engine.queue);
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor::default());
        quad.record(&mut encoder, &self.colour_view, &self.depth_view);
        if let Some(k) = kasumi {
            k.record(&mut encoder, &self.colour_view);
        }
        queue.submit([encoder.finish()]);
        read_back(device, queue, &self.colour, self.format).expect("read back")
    }
}

#[test]
fn opaque_geometry_hides_volumes_behind_it() {
    // The engine's own device (here also opened through kasumi's adapter choice).
    let Some(engine) = context() else { return };
    let view = perspective(Vec3::new(0.0, 0.0, 3.0), 40.0, 128, 96);
    let behind = Vec3::new(-0.7, 0.45, -1.0);
    let in_front = Vec3::new(-0.6, -0.45, 1.0);
    let mut visible = SplatStream::default();
    cloud(&mut visible, in_front, Vec3::new(1.0, 0.7, 0.4));
    cloud(&mut visible, Vec3::new(0.7, 0.0, 0.0), Vec3::new(0.4, 0.8, 1.0));
    let mut all = visible.clone();
    cloud(&mut all, behind, Vec3::new(1.0, 0.2, 0.9));
    sort_back_to_front(&view, &mut visible);
    sort_back_to_front(&view, &mut all);

    // The engine: its own target and depth buffer, its quad, then kasumi in the same encoder.
    let plane_colour = Vec4::new(0.2, 0.3, 0.4, 1.0);
    let clip = clip_from_world(&view, 0.1, 100.0);
    let format = wgpu::TextureFormat::Rgba32Float;
    let (device, queue) = (&engine.device, &engine.queue);
    let quad = opaque::OpaqueQuad::new(
        device,
        format,
        clip,
        [Vec3::new(-1.6, -1.3, 0.0), Vec3::new(0.0, -1.3, 0.0), Vec3::new(-1.6, 1.3, 0.0), Vec3::new(0.0, 1.3, 0.0)],
        plane_colour,
    );
    let frame = Frame::new(device, &view, format);
    let kasumi = frame.depth_tested(&engine, &view, clip, &all);
    let with_depth = frame.draw(&engine, &quad, Some(&kasumi));

    // The same without the hidden cloud and without depth, composited over the quad.
    let plane = frame.draw(&engine, &quad, None);
    let vol = gpu_render(&view, &visible, Compositing::Physical).expect("an adapter, as above");
    let expected: Vec<Vec4> = vol.pixels().iter().zip(plane.pixels()).map(|(v, p)| *v + (1.0 - v.w) * *p).collect();
    let expected = kasumi_core::Image::from_pixels(view.width, view.height, expected).expect("size");

    let (flip, rel) = assert_close("depth_path", &with_depth, &expected, 1e-3, 1e-4);
    eprintln!("depth path vs composite: FLIP {flip:.2e}, relL2 {rel:.2e}");
    // The hidden cloud's centre pixel is the bare quad; the visible one's is not.
    let px = |x: Vec3| {
        let (p, _) = view.project(x).expect("in front of the camera");
        with_depth.get(p.x as u32, p.y as u32)
    };
    assert_eq!(px(behind), plane_colour, "the cloud behind the quad leaks through");
    assert!((px(in_front) - plane_colour).truncate().length() > 0.1, "the cloud in front is missing");
    // And the hidden cloud does show without the depth test (the test can fail).
    let desc = TargetDesc { format, blend: wgpu::BlendState::PREMULTIPLIED_ALPHA_BLENDING, engine_depth: false };
    let mut no_depth = SplatRenderer::new(device, &desc);
    no_depth.prepare(device, queue, &view, None, &all).expect("prepare");
    let leaky = frame.draw(&engine, &quad, Some(&no_depth));
    let (p, _) = view.project(behind).expect("in front of the camera");
    assert_ne!(leaky.get(p.x as u32, p.y as u32), plane_colour);
}

#[test]
fn a_surface_through_a_splat_keeps_exactly_the_half_in_front() {
    let Some(engine) = context() else { return };
    let device = &engine.device;
    // Orthographic along −z; 33 px wide so the splat at the origin projects onto a pixel centre.
    let view = orthographic(Vec3::new(0.0, 0.0, 3.0), 2.0, 33, 33);
    let clip = clip_from_world(&view, 0.1, 10.0);
    let format = wgpu::TextureFormat::Rgba32Float;
    let h = 0.5;
    let sigma = 3.0;
    let stream = SplatStream {
        bases: vec![kasumi_core::splat::CellBasis::from_cell_axes(glam::Mat3::from_diagonal(Vec3::splat(h)))],
        splats: vec![kasumi_core::splat::Splat {
            centre: [0.0; 3],
            basis: 0,
            sigma,
            colour: [1.0, 1.0, 1.0],
            slope: 0,
        }],
    };
    let plane_colour = Vec4::new(0.0, 0.0, 0.0, 1.0);
    let corners =
        [Vec3::new(-2.0, -2.0, 0.0), Vec3::new(2.0, -2.0, 0.0), Vec3::new(-2.0, 2.0, 0.0), Vec3::new(2.0, 2.0, 0.0)];
    let quad = opaque::OpaqueQuad::new(device, format, clip, corners, plane_colour);
    let frame = Frame::new(device, &view, format);
    let kasumi = frame.depth_tested(&engine, &view, clip, &stream);
    let img = frame.draw(&engine, &quad, Some(&kasumi));
    // Along the axis through the centre F = h; the front half is h/2.
    let expected = 1.0 - (-sigma * h / 2.0).exp();
    let got = img.get(16, 16).x;
    assert!((got - expected).abs() < 1e-4, "half-cut splat: {got}, expected {expected}");
}

#[test]
fn a_new_depth_buffer_replaces_the_old_without_a_new_upload() {
    let Some(engine) = context() else { return };
    let device = &engine.device;
    let view = perspective(Vec3::new(0.0, 0.0, 3.0), 40.0, 96, 64);
    let mut stream = SplatStream::default();
    cloud(&mut stream, Vec3::new(-0.5, 0.0, -0.5), Vec3::new(1.0, 0.7, 0.4));
    cloud(&mut stream, Vec3::new(0.5, 0.0, 0.5), Vec3::new(0.4, 0.8, 1.0));
    sort_back_to_front(&view, &mut stream);
    let clip = clip_from_world(&view, 0.1, 100.0);
    let format = wgpu::TextureFormat::Rgba32Float;
    // A surface at z = 0 across the whole view: it hides the cloud behind it only.
    let corners =
        [Vec3::new(-3.0, -3.0, 0.0), Vec3::new(3.0, -3.0, 0.0), Vec3::new(-3.0, 3.0, 0.0), Vec3::new(3.0, 3.0, 0.0)];
    let quad = opaque::OpaqueQuad::new(device, format, clip, corners, Vec4::new(0.1, 0.2, 0.3, 1.0));
    let frame = Frame::new(device, &view, format);
    let expected = frame.draw(&engine, &quad, Some(&frame.depth_tested(&engine, &view, clip, &stream)));

    // Prepared against another frame's depth buffer (and another projection), then pointed at
    // this frame's: the same pixels as preparing against this one.
    let other = Frame::new(device, &view, format);
    let mut kasumi = other.depth_tested(&engine, &view, clip_from_world(&view, 0.5, 10.0), &stream);
    let uploaded = kasumi.prepared_splats();
    let stale = frame.draw(&engine, &quad, Some(&kasumi));
    assert_ne!(stale.pixels(), expected.pixels(), "the other depth buffer must change the image (the test can fail)");
    kasumi
        .set_engine_depth(device, &engine.queue, EngineDepth { view: &frame.depth_view, clip_from_world: clip })
        .expect("rebind");
    assert_eq!(kasumi.prepared_splats(), uploaded);
    let got = frame.draw(&engine, &quad, Some(&kasumi));
    assert_eq!(got.pixels(), expected.pixels());

    // Without engine depth there is nothing to rebind.
    let desc = TargetDesc { format, blend: wgpu::BlendState::PREMULTIPLIED_ALPHA_BLENDING, engine_depth: false };
    let mut plain = SplatRenderer::new(device, &desc);
    let rebind =
        plain.set_engine_depth(device, &engine.queue, EngineDepth { view: &frame.depth_view, clip_from_world: clip });
    assert!(rebind.is_err());
}

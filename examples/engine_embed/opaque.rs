//! The "engine" side of the example: a pipeline that clears a colour and a depth target and
//! draws one opaque, depth-writing quad (`shaders/opaque_quad.wgsl`).

use bytemuck::{Pod, Zeroable};
use glam::{Mat4, Vec3, Vec4};
use kasumi_gpu::ShaderPipeline;
use wgpu::util::DeviceExt;

/// Depth format the example's engine uses.
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct QuadUniform {
    clip_from_world: [[f32; 4]; 4],
    colour: [f32; 4],
    corners: [[f32; 4]; 4],
}

/// One opaque quad and the pipeline that draws it.
pub struct OpaqueQuad {
    pipeline: wgpu::RenderPipeline,
    bind_group: wgpu::BindGroup,
}

impl OpaqueQuad {
    /// A quad with `corners` (triangle-strip order) of flat `colour`, seen through `clip`.
    pub fn new(
        device: &wgpu::Device,
        format: wgpu::TextureFormat,
        clip: Mat4,
        corners: [Vec3; 4],
        colour: Vec4,
    ) -> Self {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("opaque quad"),
            source: wgpu::ShaderSource::Wgsl(include_str!("../../shaders/opaque_quad.wgsl").into()),
        });
        let uniform = QuadUniform {
            clip_from_world: clip.to_cols_array_2d(),
            colour: colour.into(),
            corners: corners.map(|c| c.extend(1.0).into()),
        };
        let buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("opaque quad"),
            contents: bytemuck::bytes_of(&uniform),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let pipeline = ShaderPipeline {
            label: "opaque quad",
            module: &module,
            layout: None,
            fragment_entry: "fs_main",
            topology: wgpu::PrimitiveTopology::TriangleStrip,
            target: wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: wgpu::StencilState::default(),
                bias: wgpu::DepthBiasState::default(),
            }),
        }
        .create(device);
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("opaque quad"),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: buffer.as_entire_binding() }],
        });
        Self { pipeline, bind_group }
    }

    /// Clears `colour` to transparent black and `depth` to 1, then draws the quad.
    pub fn record(&self, encoder: &mut wgpu::CommandEncoder, colour: &wgpu::TextureView, depth: &wgpu::TextureView) {
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("opaque"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: colour,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: depth,
                depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Store }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass.draw(0..4, 0..1);
    }
}

/// A render-attachment texture that can be copied out and bound (kasumi reads the depth).
pub fn target(device: &wgpu::Device, width: u32, height: u32, format: wgpu::TextureFormat) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some("engine target"),
        size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT
            | wgpu::TextureUsages::COPY_SRC
            | wgpu::TextureUsages::TEXTURE_BINDING,
        view_formats: &[],
    })
}

//! The wgpu boilerplate every kasumi pass shares, in one place: a render pipeline whose
//! geometry the vertex shader makes from `vertex_index` and `instance_index` alone (kasumi
//! draws no vertex buffers: splat polygons, the engine example's quad, the viewer's tone-map
//! triangle), and a render pass over one colour target.

/// A render pipeline without vertex buffers: vertex entry point `vs_main`, one colour target.
#[derive(Clone, Debug)]
pub struct ShaderPipeline<'a> {
    /// Debug label.
    pub label: &'a str,
    /// The module holding both entry points.
    pub module: &'a wgpu::ShaderModule,
    /// Explicit layout, or `None` to derive it from the shader.
    pub layout: Option<&'a wgpu::PipelineLayout>,
    /// Fragment entry point.
    pub fragment_entry: &'a str,
    /// How the shader's vertices make primitives.
    pub topology: wgpu::PrimitiveTopology,
    /// The colour target: format, blend state, write mask.
    pub target: wgpu::ColorTargetState,
    /// Depth test and write, when the pass has a depth attachment.
    pub depth_stencil: Option<wgpu::DepthStencilState>,
}

impl ShaderPipeline<'_> {
    /// Creates the pipeline on `device`.
    #[must_use]
    pub fn create(&self, device: &wgpu::Device) -> wgpu::RenderPipeline {
        device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some(self.label),
            layout: self.layout,
            vertex: wgpu::VertexState {
                module: self.module,
                entry_point: Some("vs_main"),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState { topology: self.topology, ..Default::default() },
            depth_stencil: self.depth_stencil.clone(),
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: self.module,
                entry_point: Some(self.fragment_entry),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                targets: &[Some(self.target.clone())],
            }),
            multiview_mask: None,
            cache: None,
        })
    }
}

/// Begins a render pass over the single colour target `target`, loading it with `load` and
/// storing the result.
pub fn colour_pass<'e>(
    encoder: &'e mut wgpu::CommandEncoder,
    label: &str,
    target: &wgpu::TextureView,
    load: wgpu::LoadOp<wgpu::Color>,
) -> wgpu::RenderPass<'e> {
    encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some(label),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view: target,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations { load, store: wgpu::StoreOp::Store },
        })],
        depth_stencil_attachment: None,
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    })
}

/// A 2D texture of `size` texels that passes render into (`RENDER_ATTACHMENT` plus `usage`),
/// one mip level, no multisampling, and its default view.
#[must_use]
pub fn render_target(
    device: &wgpu::Device,
    label: &str,
    size: [u32; 2],
    format: wgpu::TextureFormat,
    usage: wgpu::TextureUsages,
) -> (wgpu::Texture, wgpu::TextureView) {
    let texture = device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d { width: size[0], height: size[1], depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT | usage,
        view_formats: &[],
    });
    let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
    (texture, view)
}

//! The wgpu renderer: every hypothesis of a batch is one instance of a single draw call,
//! rendered into its own tile of an atlas texture (camera-frame depth in an `R32Float`
//! target, with a `Depth32Float` z-buffer), read back once per submission.
//!
//! It runs wherever wgpu finds an adapter, including headless on Mesa's lavapipe (a
//! software Vulkan driver) in CI. Triangles are not culled: the depth test keeps the
//! nearest surface, which for the closed meshes of tracked objects is the one the CPU
//! renderer keeps after culling. The near plane is [`super::cpu::NEAR_M`], the far plane
//! [`FAR_M`].

use std::sync::mpsc;

use super::cpu::NEAR_M;
use super::{CropCameras, DepthCrops, RenderError, Renderer, prepare_batch};
use crate::geometry::Pose;
use crate::mesh::TriangleMesh;

/// The far clipping plane, metres.
pub const FAR_M: f32 = 100.0;

/// Per-instance data, laid out as the shader's `Instance` (5 × vec4).
#[repr(C)]
#[derive(Clone, Copy)]
struct InstanceData {
    rows: [[f32; 4]; 3],
    intrinsics: [f32; 4],
    tile: [f32; 4],
}

impl InstanceData {
    fn to_bytes(self) -> [u8; 80] {
        let mut out = [0u8; 80];
        let values = self
            .rows
            .iter()
            .flatten()
            .chain(&self.intrinsics)
            .chain(&self.tile);
        for (chunk, v) in out.chunks_exact_mut(4).zip(values) {
            chunk.copy_from_slice(&v.to_le_bytes());
        }
        out
    }
}

/// Batched GPU rendering of hypotheses.
pub struct WgpuRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    adapter_name: String,
    max_dimension: u32,
}

impl std::fmt::Debug for WgpuRenderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WgpuRenderer")
            .field("adapter", &self.adapter_name)
            .finish()
    }
}

fn gpu_error(what: &str, e: impl std::fmt::Display) -> RenderError {
    RenderError::Gpu(format!("{what}: {e}"))
}

impl WgpuRenderer {
    /// A renderer on the first adapter wgpu finds (headless; no window needed). Fails with
    /// [`RenderError::Gpu`] when there is none.
    pub fn new() -> Result<Self, RenderError> {
        pollster::block_on(Self::new_async())
    }

    async fn new_async() -> Result<Self, RenderError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = instance
            .request_adapter(&wgpu::RequestAdapterOptions::default())
            .await
            .map_err(|e| {
                gpu_error(
                    "no GPU adapter (install a Vulkan driver, e.g. Mesa's lavapipe)",
                    e,
                )
            })?;
        let info = adapter.get_info();
        let adapter_name = info.name.clone();
        // Depth is rendered into an R32Float target; a downlevel adapter (e.g. a fallback
        // with no real driver) cannot, and must say so instead of failing validation.
        let renderable = adapter
            .get_texture_format_features(wgpu::TextureFormat::R32Float)
            .allowed_usages
            .contains(wgpu::TextureUsages::RENDER_ATTACHMENT);
        if info.backend == wgpu::Backend::Noop || !renderable {
            return Err(RenderError::Gpu(format!(
                "the adapter `{adapter_name}` ({:?}) cannot render R32Float depth targets (install a Vulkan driver, e.g. Mesa's lavapipe)",
                info.backend
            )));
        }
        let limits = wgpu::Limits::default().using_resolution(adapter.limits());
        let max_dimension = limits.max_texture_dimension_2d.min(8192);
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("beliefscope"),
                required_limits: limits,
                ..Default::default()
            })
            .await
            .map_err(|e| gpu_error("cannot open the GPU device", e))?;
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("depth.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("depth.wgsl").into()),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("hypotheses"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::VERTEX,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage { read_only: true },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::VERTEX,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("hypotheses"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("depth"),
            layout: Some(&pipeline_layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: 12,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &[wgpu::VertexAttribute {
                        format: wgpu::VertexFormat::Float32x3,
                        offset: 0,
                        shader_location: 0,
                    }],
                })],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                front_face: wgpu::FrontFace::Ccw,
                cull_mode: Some(wgpu::Face::Back),
                ..Default::default()
            },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: wgpu::TextureFormat::Depth32Float,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &shader,
                entry_point: Some("fs"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: wgpu::TextureFormat::R32Float,
                    blend: None,
                    write_mask: wgpu::ColorWrites::RED,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        Ok(Self {
            device,
            queue,
            pipeline,
            layout,
            adapter_name,
            max_dimension,
        })
    }

    /// The adapter's name (e.g. `llvmpipe (LLVM …)` for lavapipe).
    pub fn adapter_name(&self) -> &str {
        &self.adapter_name
    }

    fn buffer(&self, label: &str, bytes: &[u8], usage: wgpu::BufferUsages) -> wgpu::Buffer {
        let size = (bytes.len() as u64).max(16).next_multiple_of(4);
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage: usage | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.queue.write_buffer(&buffer, 0, bytes);
        buffer
    }

    /// Renders hypotheses `first..first + count` into one atlas of `cols` columns.
    #[allow(clippy::too_many_arguments)]
    fn render_chunk(
        &self,
        vertices: &wgpu::Buffer,
        indices: &wgpu::Buffer,
        index_count: u32,
        cameras: &CropCameras<'_>,
        poses: &[Pose],
        first: usize,
        cols: usize,
        (w, h): (u32, u32),
        out: &mut [f32],
    ) -> Result<(), RenderError> {
        let count = poses.len();
        let rows = count.div_ceil(cols);
        let (atlas_w, atlas_h) = (cols as u32 * w, rows as u32 * h);
        let mut instances = Vec::with_capacity(count * 80);
        for (k, pose) in poses.iter().enumerate() {
            let m = glam::Mat3::from_quat(pose.rotation);
            let t = pose.translation;
            let c = cameras.get(first + k);
            let (tx, ty) = ((k % cols) as f32 * w as f32, (k / cols) as f32 * h as f32);
            let data = InstanceData {
                rows: [
                    [m.x_axis.x, m.y_axis.x, m.z_axis.x, t.x],
                    [m.x_axis.y, m.y_axis.y, m.z_axis.y, t.y],
                    [m.x_axis.z, m.y_axis.z, m.z_axis.z, t.z],
                ],
                intrinsics: [c.fx, c.fy, c.cx, c.cy],
                tile: [tx, ty, w as f32, h as f32],
            };
            instances.extend_from_slice(&data.to_bytes());
        }
        let instance_buffer = self.buffer("instances", &instances, wgpu::BufferUsages::STORAGE);
        let globals: Vec<u8> = [atlas_w as f32, atlas_h as f32, NEAR_M, FAR_M]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let globals = self.buffer("globals", &globals, wgpu::BufferUsages::UNIFORM);
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("hypotheses"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: instance_buffer.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: globals.as_entire_binding(),
                },
            ],
        });
        let extent = wgpu::Extent3d {
            width: atlas_w,
            height: atlas_h,
            depth_or_array_layers: 1,
        };
        let target = self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("atlas"),
            size: extent,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::R32Float,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let zbuffer = self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("z-buffer"),
            size: extent,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Depth32Float,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        });
        let bytes_per_row = (atlas_w * 4).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
        let readback = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: u64::from(bytes_per_row) * u64::from(atlas_h),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let target_view = target.create_view(&Default::default());
        let zbuffer_view = zbuffer.create_view(&Default::default());
        let mut encoder = self.device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("hypotheses"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &target_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &zbuffer_view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.set_vertex_buffer(0, vertices.slice(..));
            pass.set_index_buffer(indices.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..index_count, 0, 0..count as u32);
        }
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &target,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(bytes_per_row),
                    rows_per_image: Some(atlas_h),
                },
            },
            extent,
        );
        self.queue.submit([encoder.finish()]);
        let (tx, rx) = mpsc::channel();
        readback.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| gpu_error("waiting for the GPU", e))?;
        rx.recv()
            .map_err(|e| gpu_error("reading back", e))?
            .map_err(|e| gpu_error("reading back", e))?;
        {
            let data = readback
                .slice(..)
                .get_mapped_range()
                .map_err(|e| gpu_error("reading back", e))?;
            let pixels = w as usize * h as usize;
            for k in 0..count {
                let (tx, ty) = ((k % cols) * w as usize, (k / cols) * h as usize);
                let crop = &mut out[k * pixels..(k + 1) * pixels];
                for y in 0..h as usize {
                    let row = (ty + y) * bytes_per_row as usize + tx * 4;
                    for x in 0..w as usize {
                        let b = &data[row + 4 * x..row + 4 * x + 4];
                        crop[y * w as usize + x] = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                    }
                }
            }
        }
        readback.unmap();
        Ok(())
    }
}

impl Renderer for WgpuRenderer {
    fn name(&self) -> &str {
        "wgpu"
    }

    fn render(
        &mut self,
        mesh: &TriangleMesh,
        cameras: CropCameras<'_>,
        camera_from_object: &[Pose],
        out: &mut DepthCrops,
    ) -> Result<(), RenderError> {
        let n = camera_from_object.len();
        let (w, h) = prepare_batch(&cameras, camera_from_object, out)?;
        if n == 0 || w == 0 || h == 0 || mesh.triangles.is_empty() {
            out.depth_m_mut().fill(0.0);
            return Ok(());
        }
        if w > self.max_dimension || h > self.max_dimension {
            return Err(RenderError::Gpu(format!(
                "crops of {w}×{h} exceed the adapter's {} pixel texture limit",
                self.max_dimension
            )));
        }
        let vertex_bytes: Vec<u8> = mesh
            .positions
            .iter()
            .flat_map(|p| p.to_array())
            .flat_map(f32::to_le_bytes)
            .collect();
        let index_bytes: Vec<u8> = mesh
            .triangles
            .iter()
            .flatten()
            .flat_map(|i| i.to_le_bytes())
            .collect();
        let vertices = self.buffer("vertices", &vertex_bytes, wgpu::BufferUsages::VERTEX);
        let indices = self.buffer("indices", &index_bytes, wgpu::BufferUsages::INDEX);
        let index_count = (mesh.triangles.len() * 3) as u32;
        let cols = (self.max_dimension / w).max(1) as usize;
        let rows = (self.max_dimension / h).max(1) as usize;
        let per_atlas = cols * rows;
        let pixels = w as usize * h as usize;
        let depth = out.depth_m_mut();
        let mut first = 0;
        while first < n {
            let count = per_atlas.min(n - first);
            // A near-square atlas keeps framebuffer coordinates small (f32 precision).
            let cols = cols
                .min((count as f64).sqrt().ceil() as usize)
                .max(count.div_ceil(rows));
            self.render_chunk(
                &vertices,
                &indices,
                index_count,
                &cameras,
                &camera_from_object[first..first + count],
                first,
                cols,
                (w, h),
                &mut depth[first * pixels..(first + count) * pixels],
            )?;
            first += count;
        }
        Ok(())
    }
}

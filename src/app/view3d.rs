//! The 3D view: a wgpu paint callback drawing coloured points (the scene cloud from the
//! depth image, the object's surface at the ground truth and at each estimate, and the
//! particles) as screen-facing squares, seen through an orbit camera.
//!
//! The points are sorted far to near on the CPU and drawn without a depth buffer, so the
//! callback fits any egui render pass (eframe's window, egui_kittest's offscreen target).

use eframe::egui_wgpu::{self, CallbackResources, CallbackTrait, ScreenDescriptor, wgpu};
use glam::{Mat4, Vec3};

/// One point to draw: position in the camera frame (metres), colour, size in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScenePoint {
    /// Position in the camera frame, metres.
    pub position_m: Vec3,
    /// Colour (RGBA, sRGB).
    pub rgba: [u8; 4],
    /// Side of the drawn square, pixels.
    pub size_px: f32,
}

/// An orbit camera around a target in the sensor's camera frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OrbitCamera {
    /// The point looked at, metres (camera frame of the sensor).
    pub target_m: [f32; 3],
    /// Distance from the target, metres.
    pub distance_m: f32,
    /// Rotation about the sensor's vertical axis, radians.
    pub yaw_rad: f32,
    /// Elevation, radians.
    pub pitch_rad: f32,
}

impl Default for OrbitCamera {
    fn default() -> Self {
        Self {
            target_m: [0.0, 0.0, 0.8],
            distance_m: 0.5,
            yaw_rad: 0.5,
            pitch_rad: 0.35,
        }
    }
}

impl OrbitCamera {
    /// The eye position in the sensor frame.
    pub fn eye(&self) -> Vec3 {
        // The sensor looks along +z with y down; the orbit starts behind the sensor.
        let (sy, cy) = self.yaw_rad.sin_cos();
        let (sp, cp) = self.pitch_rad.sin_cos();
        let offset = Vec3::new(sy * cp, -sp, -cy * cp) * self.distance_m;
        Vec3::from(self.target_m) + offset
    }

    /// The clip-from-sensor matrix for a viewport of `aspect` (width / height).
    pub fn clip_from_sensor(&self, aspect: f32) -> Mat4 {
        let view = Mat4::look_at_rh(self.eye(), Vec3::from(self.target_m), Vec3::NEG_Y);
        let proj = Mat4::perspective_rh(50f32.to_radians(), aspect.max(1e-3), 0.01, 20.0);
        proj * view
    }

    /// Applies a mouse drag (orbit) and scroll (zoom), in points.
    pub fn drag(&mut self, delta_x: f32, delta_y: f32, scroll: f32) {
        self.yaw_rad += delta_x * 0.01;
        self.pitch_rad = (self.pitch_rad + delta_y * 0.01).clamp(-1.5, 1.5);
        self.distance_m = (self.distance_m * (-scroll * 0.002).exp()).clamp(0.05, 10.0);
    }
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Instance {
    position: [f32; 3],
    size_px: f32,
    rgba: [u8; 4],
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Uniforms {
    clip_from_sensor: [[f32; 4]; 4],
    viewport_px: [f32; 2],
    _pad: [f32; 2],
}

/// The pipeline and buffers, kept in egui-wgpu's callback resources.
pub struct PointPipeline {
    pipeline: wgpu::RenderPipeline,
    uniforms: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    instances: wgpu::Buffer,
    capacity: usize,
    drawn: u32,
}

const SHADER: &str = r#"
struct Uniforms {
    clip_from_sensor: mat4x4<f32>,
    viewport_px: vec2<f32>,
    pad: vec2<f32>,
};
@group(0) @binding(0) var<uniform> u: Uniforms;

struct Out {
    @builtin(position) clip: vec4<f32>,
    @location(0) colour: vec4<f32>,
};

@vertex
fn vs(@builtin(vertex_index) v: u32,
      @location(0) position: vec3<f32>,
      @location(1) size_px: f32,
      @location(2) colour: vec4<f32>) -> Out {
    var corners = array<vec2<f32>, 6>(
        vec2(-0.5, -0.5), vec2(0.5, -0.5), vec2(0.5, 0.5),
        vec2(-0.5, -0.5), vec2(0.5, 0.5), vec2(-0.5, 0.5));
    var clip = u.clip_from_sensor * vec4(position, 1.0);
    let offset = corners[v] * size_px * 2.0 / u.viewport_px;
    clip = vec4(clip.xy + offset * clip.w, clip.z, clip.w);
    var out: Out;
    out.clip = clip;
    out.colour = colour;
    return out;
}

@fragment
fn fs(in: Out) -> @location(0) vec4<f32> {
    return in.colour;
}
"#;

impl PointPipeline {
    /// Builds the pipeline for render passes of `format` (no MSAA, no depth).
    pub fn new(device: &wgpu::Device, format: wgpu::TextureFormat) -> Self {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("beliefscope points"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("beliefscope points"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("beliefscope points"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("beliefscope points"),
            layout: Some(&pipeline_layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<Instance>() as u64,
                    step_mode: wgpu::VertexStepMode::Instance,
                    attributes: &wgpu::vertex_attr_array![
                        0 => Float32x3, 1 => Float32, 2 => Unorm8x4
                    ],
                })],
            },
            fragment: Some(wgpu::FragmentState {
                module: &shader,
                entry_point: Some("fs"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: None,
            multisample: wgpu::MultisampleState::default(),
            multiview_mask: None,
            cache: None,
        });
        let uniforms = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("beliefscope points uniforms"),
            size: std::mem::size_of::<Uniforms>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("beliefscope points"),
            layout: &layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: uniforms.as_entire_binding(),
            }],
        });
        let capacity = 1024;
        let instances = Self::instance_buffer(device, capacity);
        Self {
            pipeline,
            uniforms,
            bind_group,
            instances,
            capacity,
            drawn: 0,
        }
    }

    fn instance_buffer(device: &wgpu::Device, capacity: usize) -> wgpu::Buffer {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("beliefscope points instances"),
            size: (capacity * std::mem::size_of::<Instance>()) as u64,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// Registers the pipeline with an egui-wgpu render state (once, at start-up).
    pub fn install(render_state: &egui_wgpu::RenderState) {
        let pipeline = Self::new(&render_state.device, render_state.target_format);
        render_state
            .renderer
            .write()
            .callback_resources
            .insert(pipeline);
    }
}

/// One frame of the 3D view, handed to egui as a paint callback.
pub struct PointsCallback {
    /// The points, sorted far to near for `camera`.
    pub points: Vec<ScenePoint>,
    /// The camera.
    pub camera: OrbitCamera,
    /// The size of the view, points.
    pub size_points: [f32; 2],
}

impl PointsCallback {
    /// A callback drawing `points` through `camera` into a view of `size_points` (sorted
    /// here, far to near).
    pub fn new(mut points: Vec<ScenePoint>, camera: OrbitCamera, size_points: [f32; 2]) -> Self {
        let eye = camera.eye();
        points.sort_by(|a, b| {
            let da = a.position_m.distance_squared(eye);
            let db = b.position_m.distance_squared(eye);
            db.total_cmp(&da)
        });
        Self {
            points,
            camera,
            size_points,
        }
    }
}

impl CallbackTrait for PointsCallback {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        screen: &ScreenDescriptor,
        _encoder: &mut wgpu::CommandEncoder,
        resources: &mut CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        let Some(p) = resources.get_mut::<PointPipeline>() else {
            return Vec::new();
        };
        let _ = screen;
        let [w, h] = self.size_points.map(|v| v.max(1.0));
        let uniforms = Uniforms {
            clip_from_sensor: self.camera.clip_from_sensor(w / h).to_cols_array_2d(),
            viewport_px: [w, h],
            _pad: [0.0; 2],
        };
        queue.write_buffer(&p.uniforms, 0, bytemuck::bytes_of(&uniforms));
        if self.points.len() > p.capacity {
            p.capacity = self.points.len().next_power_of_two();
            p.instances = PointPipeline::instance_buffer(device, p.capacity);
        }
        let instances: Vec<Instance> = self
            .points
            .iter()
            .map(|s| Instance {
                position: s.position_m.to_array(),
                size_px: s.size_px,
                rgba: s.rgba,
            })
            .collect();
        if !instances.is_empty() {
            queue.write_buffer(&p.instances, 0, bytemuck::cast_slice(&instances));
        }
        p.drawn = instances.len() as u32;
        Vec::new()
    }

    fn paint(
        &self,
        info: egui::PaintCallbackInfo,
        render_pass: &mut wgpu::RenderPass<'static>,
        resources: &CallbackResources,
    ) {
        let _ = info;
        let Some(p) = resources.get::<PointPipeline>() else {
            return;
        };
        if p.drawn == 0 {
            return;
        }
        render_pass.set_pipeline(&p.pipeline);
        render_pass.set_bind_group(0, &p.bind_group, &[]);
        render_pass.set_vertex_buffer(0, p.instances.slice(..));
        render_pass.draw(0..6, 0..p.drawn);
    }
}

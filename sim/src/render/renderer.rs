//! The batched renderer: the views of many episodes drawn into one atlas in one submission,
//! read back with one copy, with two slots so the CPU can step physics while a batch renders.

use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};

use bytemuck::{Pod, Zeroable};
use wgpu::util::DeviceExt;

use crate::math::{DMat4, DVec3};

use super::RenderError;
use super::camera::{Camera, Projection};
use super::device::RenderDevice;
use super::frame::Frame;
use super::mesh::{MESH_KINDS, MeshKind, MeshVertex, unit_meshes};
use super::scene::{GpuInstance, Scene, Shape};

/// One view to render: a scene and a camera (all views of a batch share the image size).
#[derive(Debug, Clone, Copy)]
pub struct ViewRequest<'a> {
    /// The scene.
    pub scene: &'a Scene,
    /// The camera.
    pub camera: Camera,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct GpuView {
    view_proj: [[f32; 4]; 4],
    inv_view_proj: [[f32; 4]; 4],
    cam_pos: [f32; 4],
    cam_fwd: [f32; 4],
    sun: [f32; 4],
    params: [f32; 4],
    noise_offset: [f32; 4],
    sky_zenith: [f32; 4],
    sky_horizon: [f32; 4],
    _pad: [f32; 4],
}

/// Uniform stride per view (the dynamic-offset alignment).
const VIEW_STRIDE: u64 = 256;
const COLOUR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
/// Object id and planar depth (f32 bits) per pixel.
const ID_DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rg32Uint;
const ZBUF_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

struct Targets {
    tile: (u32, u32),
    cols: u32,
    rows: u32,
    size: (u32, u32),
    views: [wgpu::TextureView; 3],
    textures: [wgpu::Texture; 2],
    readback: wgpu::Buffer,
    /// Padded bytes per row of the colour plane and of the id/depth plane.
    row_bytes: [u32; 2],
    /// Offset of the id/depth plane in the readback buffer.
    plane_offset: u64,
}

struct Slot {
    targets: Option<Targets>,
    views: wgpu::Buffer,
    view_capacity: u64,
    instances: wgpu::Buffer,
    instance_capacity: u64,
    bind_group: wgpu::BindGroup,
    /// 0 idle, 1 mapping, 2 mapped, 3 map failed.
    map_state: Arc<AtomicU8>,
    busy: bool,
    submission: Option<wgpu::SubmissionIndex>,
    count: usize,
}

/// A submitted batch; pass it to [`Renderer::wait`] to get its frames.
#[derive(Debug)]
#[must_use = "a pending batch holds its slot until waited for"]
pub struct Pending {
    slot: usize,
}

/// Renders scenes to RGB, instance ids and depth.
pub struct Renderer {
    dev: RenderDevice,
    objects: wgpu::RenderPipeline,
    sky: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    mesh_vertices: wgpu::Buffer,
    mesh_indices: wgpu::Buffer,
    mesh_ranges: [(u32, u32, i32); MESH_KINDS],
    slots: [Slot; 2],
    next: usize,
    scratch: Vec<GpuInstance>,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("device", &self.dev)
            .finish()
    }
}

fn target(
    device: &wgpu::Device,
    size: (u32, u32),
    format: wgpu::TextureFormat,
    copy: bool,
) -> wgpu::Texture {
    let mut usage = wgpu::TextureUsages::RENDER_ATTACHMENT;
    if copy {
        usage |= wgpu::TextureUsages::COPY_SRC;
    }
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some("aviary-target"),
        size: wgpu::Extent3d {
            width: size.0,
            height: size.1,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
    })
}

fn mat4_to_f32(m: &DMat4) -> [[f32; 4]; 4] {
    m.to_cols_array_2d().map(|c| c.map(|v| v as f32))
}

fn f64_mat(m: &[[f32; 4]; 4]) -> DMat4 {
    DMat4::from_cols_array_2d(&m.map(|c| c.map(f64::from)))
}

impl Renderer {
    /// A renderer on the environment's default adapter.
    pub fn new() -> Result<Self, RenderError> {
        Self::with_device(RenderDevice::new()?)
    }

    /// A renderer on a given device.
    pub fn with_device(dev: RenderDevice) -> Result<Self, RenderError> {
        let device = &dev.device;
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("aviary-scene"),
            source: wgpu::ShaderSource::Wgsl(include_str!("scene.wgsl").into()),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("aviary-view"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: true,
                    min_binding_size: wgpu::BufferSize::new(std::mem::size_of::<GpuView>() as u64),
                },
                count: None,
            }],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("aviary-scene"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let targets = [
            Some(wgpu::ColorTargetState {
                format: COLOUR_FORMAT,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            }),
            Some(wgpu::ColorTargetState {
                format: ID_DEPTH_FORMAT,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            }),
        ];
        let mesh_attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3];
        let inst_attrs = wgpu::vertex_attr_array![2 => Float32x4, 3 => Float32x3, 4 => Uint32, 5 => Float32x3, 6 => Uint32];
        let vertex_buffers = [
            Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<MeshVertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &mesh_attrs,
            }),
            Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<GpuInstance>() as u64,
                step_mode: wgpu::VertexStepMode::Instance,
                attributes: &inst_attrs,
            }),
        ];
        let objects = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("aviary-objects"),
            layout: Some(&pipeline_layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &vertex_buffers,
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                front_face: wgpu::FrontFace::Ccw,
                cull_mode: Some(wgpu::Face::Back),
                ..Default::default()
            },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: ZBUF_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &shader,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &targets,
            }),
            multiview_mask: None,
            cache: None,
        });
        let sky = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("aviary-sky"),
            layout: Some(&pipeline_layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some("vs_sky"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: Some(wgpu::DepthStencilState {
                format: ZBUF_FORMAT,
                depth_write_enabled: Some(false),
                depth_compare: Some(wgpu::CompareFunction::LessEqual),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &shader,
                entry_point: Some("fs_sky"),
                compilation_options: Default::default(),
                targets: &targets,
            }),
            multiview_mask: None,
            cache: None,
        });

        let meshes = unit_meshes();
        let mut vertices: Vec<MeshVertex> = Vec::new();
        let mut indices: Vec<u32> = Vec::new();
        let mut mesh_ranges = [(0u32, 0u32, 0i32); MESH_KINDS];
        for (k, m) in meshes.iter().enumerate() {
            mesh_ranges[k] = (
                indices.len() as u32,
                m.indices.len() as u32,
                vertices.len() as i32,
            );
            vertices.extend_from_slice(&m.vertices);
            indices.extend_from_slice(&m.indices);
        }
        let mesh_vertices = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("aviary-mesh-vertices"),
            contents: bytemuck::cast_slice(&vertices),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let mesh_indices = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("aviary-mesh-indices"),
            contents: bytemuck::cast_slice(&indices),
            usage: wgpu::BufferUsages::INDEX,
        });
        let slots = [
            Self::make_slot(device, &layout, 64, 4096),
            Self::make_slot(device, &layout, 64, 4096),
        ];
        Ok(Self {
            dev,
            objects,
            sky,
            layout,
            mesh_vertices,
            mesh_indices,
            mesh_ranges,
            slots,
            next: 0,
            scratch: Vec::new(),
        })
    }

    fn make_slot(
        device: &wgpu::Device,
        layout: &wgpu::BindGroupLayout,
        views: u64,
        instances: u64,
    ) -> Slot {
        let view_buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("aviary-views"),
            size: views * VIEW_STRIDE,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let inst_buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("aviary-instances"),
            size: instances * std::mem::size_of::<GpuInstance>() as u64,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("aviary-view"),
            layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &view_buf,
                    offset: 0,
                    size: wgpu::BufferSize::new(std::mem::size_of::<GpuView>() as u64),
                }),
            }],
        });
        Slot {
            targets: None,
            views: view_buf,
            view_capacity: views,
            instances: inst_buf,
            instance_capacity: instances,
            bind_group,
            map_state: Arc::new(AtomicU8::new(0)),
            busy: false,
            submission: None,
            count: 0,
        }
    }

    /// The device in use.
    pub fn device(&self) -> &RenderDevice {
        &self.dev
    }

    fn make_targets(&self, tile: (u32, u32), count: u32) -> Targets {
        let device = &self.dev.device;
        let max = device.limits().max_texture_dimension_2d;
        let cols = count
            .clamp(1, (max / tile.0).max(1))
            .min((count as f64).sqrt().ceil() as u32)
            .max(1);
        let rows = count.div_ceil(cols);
        let size = (cols * tile.0, rows * tile.1);
        let colour = target(device, size, COLOUR_FORMAT, true);
        let id_depth = target(device, size, ID_DEPTH_FORMAT, true);
        let zbuf = target(device, size, ZBUF_FORMAT, false);
        let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let row_bytes = [
            (size.0 * 4).div_ceil(align) * align,
            (size.0 * 8).div_ceil(align) * align,
        ];
        let plane_offset = row_bytes[0] as u64 * size.1 as u64;
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("aviary-readback"),
            size: plane_offset + row_bytes[1] as u64 * size.1 as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let views = [
            colour.create_view(&Default::default()),
            id_depth.create_view(&Default::default()),
            zbuf.create_view(&Default::default()),
        ];
        Targets {
            tile,
            cols,
            rows,
            size,
            views,
            textures: [colour, id_depth],
            readback,
            row_bytes,
            plane_offset,
        }
    }

    /// Culls a view's instances against its frustum, picks sphere detail by projected size
    /// and appends them grouped by mesh; returns the instance range of each mesh.
    fn collect(view: &ViewRequest<'_>, out: &mut Vec<GpuInstance>) -> [(u32, u32); MESH_KINDS] {
        let cam = &view.camera;
        let intr = cam.intrinsics;
        let f = intr.focal();
        let tan_h = 0.5 * intr.width as f64 / f;
        let tan_v = 0.5 * intr.height as f64 / f;
        let (sec_h, sec_v) = ((1.0 + tan_h * tan_h).sqrt(), (1.0 + tan_v * tan_v).sqrt());
        let mut lists: [Vec<GpuInstance>; MESH_KINDS] = Default::default();
        for inst in &view.scene.instances {
            let kind = match cam.projection {
                Projection::Orthographic { .. } => match inst.shape {
                    Shape::Cube => MeshKind::Cube,
                    Shape::Cylinder => MeshKind::Cylinder,
                    Shape::Cone => MeshKind::Cone,
                    Shape::Sphere => MeshKind::SphereMedium,
                },
                Projection::Perspective => {
                    let c = cam.to_camera(inst.centre);
                    let r = inst.radius;
                    if c.x < -r
                        || c.x > cam.far + r
                        || c.y.abs() - c.x * tan_h > r * sec_h
                        || c.z.abs() - c.x * tan_v > r * sec_v
                    {
                        continue;
                    }
                    match inst.shape {
                        Shape::Cube => MeshKind::Cube,
                        Shape::Cylinder => MeshKind::Cylinder,
                        Shape::Cone => MeshKind::Cone,
                        Shape::Sphere => {
                            let px = if c.x > r { f * r / c.x } else { f64::INFINITY };
                            if px > 24.0 {
                                MeshKind::SphereFine
                            } else if px > 6.0 {
                                MeshKind::SphereMedium
                            } else {
                                MeshKind::SphereCoarse
                            }
                        }
                    }
                }
            };
            lists[kind as usize].push(inst.gpu);
        }
        let mut ranges = [(0u32, 0u32); MESH_KINDS];
        for (k, l) in lists.iter().enumerate() {
            let start = out.len() as u32;
            out.extend_from_slice(l);
            ranges[k] = (start, out.len() as u32);
        }
        ranges
    }

    fn gpu_view(view: &ViewRequest<'_>) -> GpuView {
        let cam = &view.camera;
        let vp = cam.view_projection();
        let inv = f64_mat(&vp).inverse();
        let l = &view.scene.lighting;
        let fwd: DVec3 = cam.forward();
        GpuView {
            view_proj: vp,
            inv_view_proj: mat4_to_f32(&inv),
            cam_pos: [
                cam.position.x as f32,
                cam.position.y as f32,
                cam.position.z as f32,
                1.0,
            ],
            cam_fwd: [fwd.x as f32, fwd.y as f32, fwd.z as f32, 0.0],
            sun: [
                l.sun_direction[0],
                l.sun_direction[1],
                l.sun_direction[2],
                l.sun_intensity,
            ],
            params: [l.ambient, l.noise_amplitude, 0.0, 0.0],
            noise_offset: [l.noise_offset[0], l.noise_offset[1], l.noise_offset[2], 0.0],
            sky_zenith: [l.sky_zenith[0], l.sky_zenith[1], l.sky_zenith[2], 1.0],
            sky_horizon: [l.sky_horizon[0], l.sky_horizon[1], l.sky_horizon[2], 1.0],
            _pad: [0.0; 4],
        }
    }

    /// Submits a batch for rendering and returns without waiting. At most two batches may be
    /// pending at once.
    pub fn submit(&mut self, views: &[ViewRequest<'_>]) -> Result<Pending, RenderError> {
        let Some(first) = views.first() else {
            return Err(RenderError::EmptyBatch);
        };
        let tile = (
            first.camera.intrinsics.width,
            first.camera.intrinsics.height,
        );
        if tile.0 == 0 || tile.1 == 0 {
            return Err(RenderError::ImageSize(tile.0, tile.1));
        }
        if views
            .iter()
            .any(|v| (v.camera.intrinsics.width, v.camera.intrinsics.height) != tile)
        {
            return Err(RenderError::MixedSizes);
        }
        let slot_index = self.next;
        if self.slots[slot_index].busy {
            return Err(RenderError::TooManyPending);
        }
        self.next = (self.next + 1) % self.slots.len();
        let count = views.len() as u32;

        // Per-view uniforms and culled instances.
        let mut gpu_views = Vec::with_capacity(views.len());
        let mut ranges = Vec::with_capacity(views.len());
        self.scratch.clear();
        let mut scratch = std::mem::take(&mut self.scratch);
        for v in views {
            gpu_views.push(Self::gpu_view(v));
            ranges.push(Self::collect(v, &mut scratch));
        }
        let device = &self.dev.device;
        {
            let slot = &self.slots[slot_index];
            let need_targets = match &slot.targets {
                Some(t) => {
                    t.tile != tile
                        || t.cols * t.rows < count
                        || t.cols * t.rows > 2 * count.max(1) + 8
                }
                None => true,
            };
            let grow_views = views.len() as u64 > slot.view_capacity;
            let grow_instances = scratch.len() as u64 > slot.instance_capacity;
            if grow_views || grow_instances {
                let nv = slot
                    .view_capacity
                    .max(views.len() as u64)
                    .next_power_of_two();
                let ni = slot
                    .instance_capacity
                    .max(scratch.len() as u64)
                    .next_power_of_two();
                let targets = self.slots[slot_index].targets.take();
                self.slots[slot_index] = Self::make_slot(device, &self.layout, nv, ni);
                self.slots[slot_index].targets = targets;
            }
            if need_targets {
                let t = self.make_targets(tile, count);
                self.slots[slot_index].targets = Some(t);
            }
        }
        let queue = &self.dev.queue;
        let slot = &mut self.slots[slot_index];
        let mut view_bytes = vec![0u8; views.len() * VIEW_STRIDE as usize];
        for (i, g) in gpu_views.iter().enumerate() {
            let off = i * VIEW_STRIDE as usize;
            view_bytes[off..off + std::mem::size_of::<GpuView>()]
                .copy_from_slice(bytemuck::bytes_of(g));
        }
        queue.write_buffer(&slot.views, 0, &view_bytes);
        if !scratch.is_empty() {
            queue.write_buffer(&slot.instances, 0, bytemuck::cast_slice(&scratch));
        }
        let Some(targets) = slot.targets.as_ref() else {
            return Err(RenderError::Device("render targets missing".into()));
        };
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("aviary-batch"),
        });
        {
            let clear = |c: wgpu::Color| wgpu::Operations {
                load: wgpu::LoadOp::Clear(c),
                store: wgpu::StoreOp::Store,
            };
            let attachments = [
                Some(wgpu::RenderPassColorAttachment {
                    view: &targets.views[0],
                    depth_slice: None,
                    resolve_target: None,
                    ops: clear(wgpu::Color::BLACK),
                }),
                Some(wgpu::RenderPassColorAttachment {
                    view: &targets.views[1],
                    depth_slice: None,
                    resolve_target: None,
                    ops: clear(wgpu::Color::TRANSPARENT),
                }),
            ];
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("aviary-views"),
                color_attachments: &attachments,
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &targets.views[2],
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
            pass.set_vertex_buffer(0, self.mesh_vertices.slice(..));
            pass.set_index_buffer(self.mesh_indices.slice(..), wgpu::IndexFormat::Uint32);
            if !scratch.is_empty() {
                pass.set_vertex_buffer(1, slot.instances.slice(..));
            }
            for (i, r) in ranges.iter().enumerate() {
                let (x, y) = (
                    (i as u32 % targets.cols) * tile.0,
                    (i as u32 / targets.cols) * tile.1,
                );
                pass.set_viewport(x as f32, y as f32, tile.0 as f32, tile.1 as f32, 0.0, 1.0);
                pass.set_scissor_rect(x, y, tile.0, tile.1);
                pass.set_bind_group(0, &slot.bind_group, &[(i as u64 * VIEW_STRIDE) as u32]);
                pass.set_pipeline(&self.objects);
                for (k, &(a, b)) in r.iter().enumerate() {
                    if b > a {
                        let (first, n, base) = self.mesh_ranges[k];
                        pass.draw_indexed(first..first + n, base, a..b);
                    }
                }
                pass.set_pipeline(&self.sky);
                pass.draw(0..3, 0..1);
            }
        }
        for (p, tex) in targets.textures.iter().enumerate() {
            encoder.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo {
                    texture: tex,
                    mip_level: 0,
                    origin: wgpu::Origin3d::ZERO,
                    aspect: wgpu::TextureAspect::All,
                },
                wgpu::TexelCopyBufferInfo {
                    buffer: &targets.readback,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: if p == 0 { 0 } else { targets.plane_offset },
                        bytes_per_row: Some(targets.row_bytes[p]),
                        rows_per_image: Some(targets.size.1),
                    },
                },
                wgpu::Extent3d {
                    width: targets.size.0,
                    height: targets.size.1,
                    depth_or_array_layers: 1,
                },
            );
        }
        let submission = queue.submit(Some(encoder.finish()));
        let state = slot.map_state.clone();
        state.store(1, Ordering::SeqCst);
        targets
            .readback
            .slice(..)
            .map_async(wgpu::MapMode::Read, move |r| {
                state.store(if r.is_ok() { 2 } else { 3 }, Ordering::SeqCst);
            });
        slot.busy = true;
        slot.submission = Some(submission);
        slot.count = views.len();
        self.scratch = scratch;
        Ok(Pending { slot: slot_index })
    }

    /// Waits for a submitted batch and returns its frames in request order.
    pub fn wait(&mut self, pending: Pending) -> Result<Vec<Frame>, RenderError> {
        let slot = &mut self.slots[pending.slot];
        let submission = slot.submission.take();
        self.dev
            .device
            .poll(wgpu::PollType::Wait {
                submission_index: submission,
                timeout: None,
            })
            .map_err(|e| RenderError::Device(e.to_string()))?;
        while slot.map_state.load(Ordering::SeqCst) == 1 {
            self.dev
                .device
                .poll(wgpu::PollType::wait_indefinitely())
                .map_err(|e| RenderError::Device(e.to_string()))?;
        }
        slot.busy = false;
        if slot.map_state.load(Ordering::SeqCst) != 2 {
            return Err(RenderError::Device(
                "mapping the readback buffer failed".into(),
            ));
        }
        let Some(t) = slot.targets.as_ref() else {
            return Err(RenderError::Device("render targets missing".into()));
        };
        let frames = {
            let data = t
                .readback
                .slice(..)
                .get_mapped_range()
                .map_err(|e| RenderError::Device(e.to_string()))?;
            let (w, h) = t.tile;
            let plane = t.plane_offset as usize;
            let (row0, row1) = (t.row_bytes[0] as usize, t.row_bytes[1] as usize);
            (0..slot.count)
                .map(|i| {
                    let (x0, y0) = ((i as u32 % t.cols) * w, (i as u32 / t.cols) * h);
                    let n = (w * h) as usize;
                    let mut rgb = Vec::with_capacity(n * 3);
                    let mut ids = Vec::with_capacity(n);
                    let mut depth = Vec::with_capacity(n);
                    for y in 0..h as usize {
                        let r0 = (y0 as usize + y) * row0 + x0 as usize * 4;
                        for px in data[r0..r0 + w as usize * 4].chunks_exact(4) {
                            rgb.extend_from_slice(&px[..3]);
                        }
                        let r1 = plane + (y0 as usize + y) * row1 + x0 as usize * 8;
                        for px in data[r1..r1 + w as usize * 8].chunks_exact(8) {
                            ids.push(u32::from_le_bytes([px[0], px[1], px[2], px[3]]));
                            depth.push(f32::from_bits(u32::from_le_bytes([
                                px[4], px[5], px[6], px[7],
                            ])));
                        }
                    }
                    Frame {
                        width: w,
                        height: h,
                        rgb,
                        ids,
                        depth,
                    }
                })
                .collect()
        };
        t.readback.unmap();
        slot.map_state.store(0, Ordering::SeqCst);
        Ok(frames)
    }

    /// Renders a batch and waits for it.
    pub fn render(&mut self, views: &[ViewRequest<'_>]) -> Result<Vec<Frame>, RenderError> {
        let p = self.submit(views)?;
        self.wait(p)
    }

    /// Renders one view.
    pub fn render_one(&mut self, scene: &Scene, camera: Camera) -> Result<Frame, RenderError> {
        let mut frames = self.render(&[ViewRequest { scene, camera }])?;
        frames.pop().ok_or(RenderError::EmptyBatch)
    }
}

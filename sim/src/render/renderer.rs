//! The batched renderer: the views of many episodes drawn into one atlas in one submission,
//! read back with one copy, with two slots so the CPU can step physics while a batch renders.

use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};

use bytemuck::{Pod, Zeroable};
use wgpu::util::DeviceExt;

use crate::math::DVec3;

use super::RenderError;
use super::camera::{Camera, Projection};
use super::device::RenderDevice;
use super::frame::Frame;
use super::mesh::{MESH_KINDS, MeshKind, MeshVertex, unit_meshes};
use super::scene::{GpuInstance, Scene, Shape};

/// Instance ranges of one view: spheres, then one per mesh kind.
#[derive(Debug, Clone, Copy, Default)]
struct Ranges([(u32, u32); MESH_KINDS + 1]);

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
    cam_pos: [f32; 4],
    cam_fwd: [f32; 4],
    sun: [f32; 4],
    params: [f32; 4],
    noise_offset: [f32; 4],
}

/// Uniform stride per view (the dynamic-offset alignment).
const VIEW_STRIDE: u64 = 256;
const COLOUR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
/// Object id and planar depth (f32 bits) per pixel.
const ID_DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rg32Uint;
const ZBUF_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Render targets of one slot: texture arrays with one layer per view, so every view is
/// rasterised at the same pixel coordinates whatever its position in the batch (a view renders
/// the same bytes alone or among 63 others).
struct Targets {
    tile: (u32, u32),
    layers: u32,
    /// Colour, id/depth and depth-buffer views of each layer.
    layer_views: Vec<[wgpu::TextureView; 3]>,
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
    /// Sphere pipelines for pinhole and orthographic cameras.
    spheres: [wgpu::RenderPipeline; 2],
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
    layers: u32,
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
            depth_or_array_layers: layers,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
    })
}

fn layer_view(t: &wgpu::Texture, layer: u32) -> wgpu::TextureView {
    t.create_view(&wgpu::TextureViewDescriptor {
        label: Some("aviary-layer"),
        dimension: Some(wgpu::TextureViewDimension::D2),
        base_array_layer: layer,
        array_layer_count: Some(1),
        ..Default::default()
    })
}

impl Renderer {
    /// A renderer on the environment's default adapter.
    pub fn new() -> Result<Self, RenderError> {
        Self::with_device(RenderDevice::new()?)
    }

    /// A renderer on a given device.
    pub fn with_device(dev: RenderDevice) -> Result<Self, RenderError> {
        let device = &dev.device;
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
        let (objects, spheres) = Self::scene_pipelines(device, &layout);
        let (mesh_vertices, mesh_indices, mesh_ranges) = Self::mesh_buffers(device);
        let slots = [
            Self::make_slot(device, &layout, 64, 4096),
            Self::make_slot(device, &layout, 64, 4096),
        ];
        Ok(Self {
            dev,
            objects,
            spheres,
            layout,
            mesh_vertices,
            mesh_indices,
            mesh_ranges,
            slots,
            next: 0,
            scratch: Vec::new(),
        })
    }

    /// The render pipelines of a scene: instanced meshes, and spheres as CPU-expanded
    /// billboards for the perspective and the orthographic camera.
    fn scene_pipelines(
        device: &wgpu::Device,
        layout: &wgpu::BindGroupLayout,
    ) -> (wgpu::RenderPipeline, [wgpu::RenderPipeline; 2]) {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("aviary-scene"),
            source: wgpu::ShaderSource::Wgsl(include_str!("scene.wgsl").into()),
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("aviary-scene"),
            bind_group_layouts: &[Some(layout)],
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
        // Spheres are expanded on the CPU to six vertices each (one billboard) and drawn without
        // instancing: llvmpipe pays several microseconds per instance, so hundreds of leaf
        // clusters drawn as instances cost more than all their pixels.
        let sphere_buffers = [
            None,
            Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<GpuInstance>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &inst_attrs,
            }),
        ];
        let sphere_pipeline = |ortho: bool| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some("aviary-spheres"),
                layout: Some(&pipeline_layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some("vs_sphere"),
                    compilation_options: wgpu::PipelineCompilationOptions {
                        constants: &[("ORTHOGRAPHIC", if ortho { 1.0 } else { 0.0 })],
                        ..Default::default()
                    },
                    buffers: &sphere_buffers,
                },
                primitive: wgpu::PrimitiveState::default(),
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
                    entry_point: Some("fs_sphere"),
                    compilation_options: wgpu::PipelineCompilationOptions {
                        constants: &[("ORTHOGRAPHIC", if ortho { 1.0 } else { 0.0 })],
                        ..Default::default()
                    },
                    targets: &targets,
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let spheres = [sphere_pipeline(false), sphere_pipeline(true)];
        (objects, spheres)
    }

    /// Every unit mesh in one vertex and one index buffer, with each kind's (first index,
    /// index count, base vertex).
    fn mesh_buffers(
        device: &wgpu::Device,
    ) -> (wgpu::Buffer, wgpu::Buffer, [(u32, u32, i32); MESH_KINDS]) {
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
        (mesh_vertices, mesh_indices, mesh_ranges)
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
        let layers = count.clamp(1, device.limits().max_texture_array_layers);
        let colour = target(device, tile, layers, COLOUR_FORMAT, true);
        let id_depth = target(device, tile, layers, ID_DEPTH_FORMAT, true);
        let zbuf = target(device, tile, 1, ZBUF_FORMAT, false);
        let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let row_bytes = [
            (tile.0 * 4).div_ceil(align) * align,
            (tile.0 * 8).div_ceil(align) * align,
        ];
        let plane_offset = row_bytes[0] as u64 * tile.1 as u64 * layers as u64;
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("aviary-readback"),
            size: plane_offset + row_bytes[1] as u64 * tile.1 as u64 * layers as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let zview = zbuf.create_view(&Default::default());
        let layer_views = (0..layers)
            .map(|i| {
                [
                    layer_view(&colour, i),
                    layer_view(&id_depth, i),
                    zview.clone(),
                ]
            })
            .collect();
        Targets {
            tile,
            layers,
            layer_views,
            textures: [colour, id_depth],
            readback,
            row_bytes,
            plane_offset,
        }
    }

    /// Culls a view's instances against its frustum and appends them, front to back, grouped
    /// by pipeline: spheres first, then each mesh. Returns the instance range of each group.
    fn collect(view: &ViewRequest<'_>, out: &mut Vec<GpuInstance>) -> Ranges {
        let cam = &view.camera;
        let intr = cam.intrinsics;
        let f = intr.focal();
        let tan_h = 0.5 * intr.width as f64 / f;
        let tan_v = 0.5 * intr.height as f64 / f;
        let (sec_h, sec_v) = ((1.0 + tan_h * tan_h).sqrt(), (1.0 + tan_v * tan_v).sqrt());
        let ortho = matches!(cam.projection, Projection::Orthographic { .. });
        let mut lists: [Vec<(f64, GpuInstance)>; MESH_KINDS + 1] = Default::default();
        for inst in &view.scene.instances {
            let c = cam.to_camera(inst.centre);
            let r = inst.radius;
            if !ortho {
                if c.x < -r
                    || c.x > cam.far + r
                    || c.y.abs() - c.x * tan_h > r * sec_h
                    || c.z.abs() - c.x * tan_v > r * sec_v
                {
                    continue;
                }
                // A camera inside a sphere sees none of it (as with a closed mesh).
                if inst.shape == Shape::Sphere && c.length() < r + cam.near {
                    continue;
                }
            }
            let group = match inst.shape {
                Shape::Sphere => 0,
                Shape::Cube => 1 + MeshKind::Cube as usize,
                Shape::Cylinder => 1 + MeshKind::Cylinder as usize,
                Shape::Cone => 1 + MeshKind::Cone as usize,
            };
            lists[group].push((c.x - r, inst.gpu));
        }
        let mut ranges = Ranges::default();
        for (k, l) in lists.iter_mut().enumerate() {
            // Front to back, so the depth test rejects hidden fragments before shading them.
            l.sort_by(|a, b| a.0.total_cmp(&b.0));
            if k == 0 {
                // Six vertices per sphere, starting at a multiple of six (the shader takes the
                // billboard corner from the vertex index).
                out.resize(out.len().div_ceil(6) * 6, GpuInstance::zeroed());
                let start = out.len() as u32;
                for (_, g) in l.iter() {
                    out.extend(std::iter::repeat_n(*g, 6));
                }
                ranges.0[k] = (start, out.len() as u32);
            } else {
                let start = out.len() as u32;
                out.extend(l.iter().map(|(_, g)| *g));
                ranges.0[k] = (start, out.len() as u32);
            }
        }
        ranges
    }

    fn gpu_view(view: &ViewRequest<'_>) -> GpuView {
        let cam = &view.camera;
        let vp = cam.view_projection();
        let l = &view.scene.lighting;
        let fwd: DVec3 = cam.forward();
        GpuView {
            view_proj: vp,
            cam_pos: [
                cam.position.x as f32,
                cam.position.y as f32,
                cam.position.z as f32,
                1.0,
            ],
            cam_fwd: [
                fwd.x as f32,
                fwd.y as f32,
                fwd.z as f32,
                if matches!(cam.projection, Projection::Orthographic { .. }) {
                    1.0
                } else {
                    0.0
                },
            ],
            sun: [
                l.sun_direction[0],
                l.sun_direction[1],
                l.sun_direction[2],
                l.sun_intensity,
            ],
            params: [l.ambient, l.noise_amplitude, cam.near as f32, 0.0],
            noise_offset: [l.noise_offset[0], l.noise_offset[1], l.noise_offset[2], 0.0],
        }
    }

    /// Submits a batch for rendering and returns without waiting. At most two batches may be
    /// pending at once.
    pub fn submit(&mut self, views: &[ViewRequest<'_>]) -> Result<Pending, RenderError> {
        let (tile, ortho) = Self::batch_layout(views)?;
        let slot_index = self.next;
        if self.slots[slot_index].busy {
            return Err(RenderError::TooManyPending);
        }
        self.next = (self.next + 1) % self.slots.len();

        // Per-view uniforms and culled instances.
        let mut gpu_views = Vec::with_capacity(views.len());
        let mut ranges = Vec::with_capacity(views.len());
        self.scratch.clear();
        let mut scratch = std::mem::take(&mut self.scratch);
        for v in views {
            gpu_views.push(Self::gpu_view(v));
            ranges.push(Self::collect(v, &mut scratch));
        }
        self.prepare_slot(slot_index, tile, views.len(), scratch.len());
        let device = &self.dev.device;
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
        // The sky is each view's clear colour: a sky pass costs a third of the frame in sparse
        // scenes on a software rasteriser.
        let sky: Vec<wgpu::Color> = views
            .iter()
            .map(|v| {
                let c = v.scene.lighting.sky;
                wgpu::Color {
                    r: c[0] as f64,
                    g: c[1] as f64,
                    b: c[2] as f64,
                    a: 1.0,
                }
            })
            .collect();
        let clear = |c: wgpu::Color| wgpu::Operations {
            load: wgpu::LoadOp::Clear(c),
            store: wgpu::StoreOp::Store,
        };
        for (i, r) in ranges.iter().enumerate() {
            let lv = &targets.layer_views[i];
            let attachments = [
                Some(wgpu::RenderPassColorAttachment {
                    view: &lv[0],
                    depth_slice: None,
                    resolve_target: None,
                    ops: clear(sky[i]),
                }),
                Some(wgpu::RenderPassColorAttachment {
                    view: &lv[1],
                    depth_slice: None,
                    resolve_target: None,
                    ops: clear(wgpu::Color::TRANSPARENT),
                }),
            ];
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("aviary-view"),
                color_attachments: &attachments,
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &lv[2],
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
            pass.set_bind_group(0, &slot.bind_group, &[(i as u64 * VIEW_STRIDE) as u32]);
            if !scratch.is_empty() {
                pass.set_vertex_buffer(1, slot.instances.slice(..));
            }
            let (a, b) = r.0[0];
            if b > a {
                pass.set_pipeline(&self.spheres[usize::from(ortho)]);
                pass.draw(a..b, 0..1);
            }
            pass.set_pipeline(&self.objects);
            pass.set_vertex_buffer(0, self.mesh_vertices.slice(..));
            pass.set_index_buffer(self.mesh_indices.slice(..), wgpu::IndexFormat::Uint32);
            for (k, &(a, b)) in r.0[1..].iter().enumerate() {
                if b > a {
                    let (first, n, base) = self.mesh_ranges[k];
                    pass.draw_indexed(first..first + n, base, a..b);
                }
            }
        }
        Self::copy_to_readback(&mut encoder, targets, tile, ranges.len() as u32);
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

    /// The common tile size `(width, height)` of a batch's views and whether they are
    /// orthographic; a batch renders one size and one projection.
    fn batch_layout(views: &[ViewRequest<'_>]) -> Result<((u32, u32), bool), RenderError> {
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
        let ortho = matches!(first.camera.projection, Projection::Orthographic { .. });
        if views.iter().any(|v| {
            (v.camera.intrinsics.width, v.camera.intrinsics.height) != tile
                || matches!(v.camera.projection, Projection::Orthographic { .. }) != ortho
        }) {
            return Err(RenderError::MixedSizes);
        }
        Ok((tile, ortho))
    }

    /// Grows slot `slot_index`'s view and instance buffers to hold `views` views and
    /// `instances` instances, and makes its render targets for `tile` if they do not fit.
    fn prepare_slot(
        &mut self,
        slot_index: usize,
        tile: (u32, u32),
        views: usize,
        instances: usize,
    ) {
        let device = &self.dev.device;
        let count = views as u32;

        let slot = &self.slots[slot_index];
        let need_targets = match &slot.targets {
            Some(t) => t.tile != tile || t.layers < count || t.layers > 2 * count + 8,
            None => true,
        };
        let grow_views = views as u64 > slot.view_capacity;
        let grow_instances = instances as u64 > slot.instance_capacity;
        if grow_views || grow_instances {
            let nv = slot.view_capacity.max(views as u64).next_power_of_two();
            let ni = slot
                .instance_capacity
                .max(instances as u64)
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

    /// Copies the first `layers` layers of every render target into the readback buffer.
    fn copy_to_readback(
        encoder: &mut wgpu::CommandEncoder,
        targets: &Targets,
        tile: (u32, u32),
        layers: u32,
    ) {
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
                        rows_per_image: Some(tile.1),
                    },
                },
                wgpu::Extent3d {
                    width: tile.0,
                    height: tile.1,
                    depth_or_array_layers: layers,
                },
            );
        }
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
                    let (w, h) = (w as usize, h as usize);
                    let mut rgb = vec![0u8; w * h * 3];
                    let mut ids = vec![0u32; w * h];
                    let mut depth = vec![0f32; w * h];
                    for y in 0..h {
                        let r0 = (i * h + y) * row0;
                        let src = &data[r0..r0 + w * 4];
                        let dst = &mut rgb[y * w * 3..(y + 1) * w * 3];
                        for (d, p) in dst.chunks_exact_mut(3).zip(src.chunks_exact(4)) {
                            d.copy_from_slice(&p[..3]);
                        }
                        let r1 = plane + (i * h + y) * row1;
                        let src = &data[r1..r1 + w * 8];
                        let (ids_row, depth_row) =
                            (&mut ids[y * w..(y + 1) * w], &mut depth[y * w..(y + 1) * w]);
                        for ((id, d), p) in ids_row
                            .iter_mut()
                            .zip(depth_row.iter_mut())
                            .zip(src.chunks_exact(8))
                        {
                            *id = u32::from_le_bytes([p[0], p[1], p[2], p[3]]);
                            *d = f32::from_bits(u32::from_le_bytes([p[4], p[5], p[6], p[7]]));
                        }
                    }
                    Frame {
                        width: w as u32,
                        height: h as u32,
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

    /// Instances the given views would draw after culling (for benchmarks).
    pub fn instances_drawn(&mut self, views: &[ViewRequest<'_>]) -> usize {
        let mut out = Vec::new();
        views
            .iter()
            .map(|v| {
                out.clear();
                let r = Self::collect(v, &mut out);
                // Spheres occupy six vertices each.
                let (a, b) = r.0[0];
                (b - a) as usize / 6
                    + r.0[1..]
                        .iter()
                        .map(|(a, b)| (b - a) as usize)
                        .sum::<usize>()
            })
            .sum()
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

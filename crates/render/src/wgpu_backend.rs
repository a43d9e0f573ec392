//! GPU backend: the same visibility buffer as [`crate::CpuRasterizer`], from
//! WGSL shaders into offscreen targets read back to the CPU, then the shared
//! [`crate::resolve`] for colour and object coordinates.
//!
//! Vertices are projected on the CPU (one 4x4 product per corner) and drawn
//! unindexed, each corner carrying its barycentric corner, camera depth and
//! triangle id; the GPU rasterizes two-sided with a `Less` depth test (the
//! first-drawn, lower id wins ties, as on the CPU) and clips at the near plane.

use std::sync::mpsc;

use nalgebra::Vector3;
use universal6d_core::{DepthImage, Image, Intrinsics, Mesh, Sim3};

use crate::rendering::{NO_TRIANGLE, camera_points, validate_inputs};
use crate::{RenderError, Renderer, Rendering, Shading, VisibilityBuffer, resolve};

const SHADER: &str = r#"
struct VOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) bary: vec3<f32>,
    @location(1) camz: f32,
    @location(2) @interpolate(flat) tri: u32,
};

@vertex
fn vs(@location(0) clip: vec4<f32>, @location(1) bary: vec3<f32>, @location(2) camz: f32, @location(3) tri: u32) -> VOut {
    var o: VOut;
    o.pos = clip;
    o.bary = bary;
    o.camz = camz;
    o.tri = tri;
    return o;
}

struct FOut {
    @location(0) attr: vec4<f32>,
    @location(1) id: u32,
};

@fragment
fn fs(i: VOut) -> FOut {
    var o: FOut;
    o.attr = vec4<f32>(i.bary, i.camz);
    o.id = i.tri + 1u;
    return o;
}
"#;

/// Far plane of the depth mapping (metres).
const FAR: f64 = 1000.0;
/// Bytes per unrolled corner: clip xyzw, barycentric xyz, camera z, id.
const STRIDE: u64 = 36;

/// Renderer on the GPU through wgpu (headless; Vulkan, Metal or DX12).
pub struct WgpuRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::RenderPipeline,
    adapter_name: String,
    /// Near clipping plane (metres).
    pub near: f64,
    /// Appearance settings for the shared resolve.
    pub shading: Shading,
}

impl std::fmt::Debug for WgpuRenderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WgpuRenderer")
            .field("adapter", &self.adapter_name)
            .field("near", &self.near)
            .finish()
    }
}

impl WgpuRenderer {
    /// Opens the default GPU adapter.
    ///
    /// # Errors
    /// [`RenderError::NoAdapter`] when no adapter or device is available (no
    /// driver, no GPU): fall back to [`crate::CpuRasterizer`].
    pub fn new() -> Result<Self, RenderError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter =
            pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
                .map_err(|e| RenderError::NoAdapter(e.to_string()))?;
        let adapter_name = adapter.get_info().name;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("universal6d"),
            required_features: wgpu::Features::empty(),
            required_limits: wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits()),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| RenderError::NoAdapter(format!("{adapter_name}: {e}")))?;
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("universal6d-visibility"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let attributes = [
            wgpu::VertexAttribute {
                format: wgpu::VertexFormat::Float32x4,
                offset: 0,
                shader_location: 0,
            },
            wgpu::VertexAttribute {
                format: wgpu::VertexFormat::Float32x3,
                offset: 16,
                shader_location: 1,
            },
            wgpu::VertexAttribute {
                format: wgpu::VertexFormat::Float32,
                offset: 28,
                shader_location: 2,
            },
            wgpu::VertexAttribute {
                format: wgpu::VertexFormat::Uint32,
                offset: 32,
                shader_location: 3,
            },
        ];
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("universal6d-visibility"),
            layout: None,
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: STRIDE,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &attributes,
                })],
            },
            primitive: wgpu::PrimitiveState {
                cull_mode: None,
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
                module: &module,
                entry_point: Some("fs"),
                compilation_options: Default::default(),
                targets: &[
                    Some(wgpu::ColorTargetState {
                        format: wgpu::TextureFormat::Rgba32Float,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    }),
                    Some(wgpu::ColorTargetState {
                        format: wgpu::TextureFormat::R32Uint,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    }),
                ],
            }),
            multiview_mask: None,
            cache: None,
        });
        Ok(Self {
            device,
            queue,
            pipeline,
            adapter_name,
            near: 1e-3,
            shading: Shading::default(),
        })
    }

    /// Name of the adapter in use (for example `llvmpipe (LLVM ...)` under lavapipe).
    pub fn adapter_name(&self) -> &str {
        &self.adapter_name
    }

    /// Rasterizes on the GPU into a visibility buffer.
    ///
    /// # Errors
    /// [`RenderError`] for invalid inputs, an image over the device's texture
    /// limit, or a GPU failure.
    pub fn rasterize(
        &self,
        mesh: &Mesh,
        pose: &Sim3,
        k: &Intrinsics,
    ) -> Result<VisibilityBuffer, RenderError> {
        let max_dim = self.device.limits().max_texture_dimension_2d;
        validate_inputs(mesh, pose, k, u64::from(max_dim) * u64::from(max_dim))?;
        if k.width > max_dim || k.height > max_dim {
            return Err(RenderError::ImageTooLarge {
                width: k.width,
                height: k.height,
                limit: u64::from(max_dim) * u64::from(max_dim),
            });
        }
        let (w, h) = (k.width, k.height);
        let (wf, hf) = (f64::from(w), f64::from(h));
        let zs = FAR / (FAR - self.near);
        let cam = camera_points(mesh, pose);
        let mut bytes: Vec<u8> = Vec::with_capacity(mesh.triangles.len() * 3 * STRIDE as usize);
        let corners = [[1.0f32, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        for (id, tri) in mesh.triangles.iter().enumerate() {
            for (c, &vi) in tri.iter().enumerate() {
                let p = cam.get(vi as usize).copied().unwrap_or_else(Vector3::zeros);
                // Clip space of the OpenCV camera: x_ndc = 2u/W − 1, y_ndc = 1 − 2v/H.
                let clip = [
                    (2.0 / wf) * (k.fx * p.x + k.cx * p.z) - p.z,
                    p.z - (2.0 / hf) * (k.fy * p.y + k.cy * p.z),
                    zs * (p.z - self.near),
                    p.z,
                ];
                for v in clip {
                    bytes.extend_from_slice(&(v as f32).to_le_bytes());
                }
                for v in corners[c] {
                    bytes.extend_from_slice(&v.to_le_bytes());
                }
                bytes.extend_from_slice(&(p.z as f32).to_le_bytes());
                bytes.extend_from_slice(&(id as u32).to_le_bytes());
            }
        }
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let vertex_buffer = wgpu::util::DeviceExt::create_buffer_init(
            &self.device,
            &wgpu::util::BufferInitDescriptor {
                label: Some("corners"),
                contents: &bytes,
                usage: wgpu::BufferUsages::VERTEX,
            },
        );
        let extent = wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        };
        let target = |format, usage| {
            self.device.create_texture(&wgpu::TextureDescriptor {
                label: None,
                size: extent,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let copy = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let attr = target(wgpu::TextureFormat::Rgba32Float, copy);
        let ids = target(wgpu::TextureFormat::R32Uint, copy);
        let depth = target(
            wgpu::TextureFormat::Depth32Float,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        );
        let (attr_view, ids_view, depth_view) = (
            attr.create_view(&Default::default()),
            ids.create_view(&Default::default()),
            depth.create_view(&Default::default()),
        );
        let align = u64::from(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
        let row_bytes = |bpp: u64| (u64::from(w) * bpp).div_ceil(align) * align;
        let readback = |bpp: u64| {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: None,
                size: row_bytes(bpp) * u64::from(h),
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            })
        };
        let (attr_buf, ids_buf) = (readback(16), readback(4));
        let mut encoder = self.device.create_command_encoder(&Default::default());
        {
            let clear = wgpu::Operations {
                load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                store: wgpu::StoreOp::Store,
            };
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("visibility"),
                color_attachments: &[
                    Some(wgpu::RenderPassColorAttachment {
                        view: &attr_view,
                        depth_slice: None,
                        resolve_target: None,
                        ops: clear,
                    }),
                    Some(wgpu::RenderPassColorAttachment {
                        view: &ids_view,
                        depth_slice: None,
                        resolve_target: None,
                        ops: clear,
                    }),
                ],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &depth_view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Store,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_vertex_buffer(0, vertex_buffer.slice(..));
            let n = u32::try_from(mesh.triangles.len() * 3)
                .map_err(|_| RenderError::Gpu("too many triangles".into()))?;
            pass.draw(0..n, 0..1);
        }
        for (tex, buf, bpp) in [(&attr, &attr_buf, 16u64), (&ids, &ids_buf, 4u64)] {
            encoder.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo {
                    texture: tex,
                    mip_level: 0,
                    origin: wgpu::Origin3d::ZERO,
                    aspect: wgpu::TextureAspect::All,
                },
                wgpu::TexelCopyBufferInfo {
                    buffer: buf,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(row_bytes(bpp) as u32),
                        rows_per_image: Some(h),
                    },
                },
                extent,
            );
        }
        self.queue.submit([encoder.finish()]);
        let (tx, rx) = mpsc::channel();
        for buf in [&attr_buf, &ids_buf] {
            let tx = tx.clone();
            buf.map_async(wgpu::MapMode::Read, .., move |r| {
                let _ = tx.send(r);
            });
        }
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Gpu(e.to_string()))?;
        for _ in 0..2 {
            rx.recv()
                .map_err(|e| RenderError::Gpu(e.to_string()))?
                .map_err(|e| RenderError::Gpu(e.to_string()))?;
        }
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(RenderError::Gpu(e.to_string()));
        }
        let attr_data = attr_buf
            .get_mapped_range(..)
            .map_err(|e| RenderError::Gpu(e.to_string()))?;
        let ids_data = ids_buf
            .get_mapped_range(..)
            .map_err(|e| RenderError::Gpu(e.to_string()))?;
        let n = (w as usize) * (h as usize);
        let (mut tri, mut bary, mut z) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        let f = |b: &[u8], i: usize| {
            b.get(i..i + 4)
                .map_or(0.0, |s| f32::from_le_bytes([s[0], s[1], s[2], s[3]]))
        };
        let u = |b: &[u8], i: usize| {
            b.get(i..i + 4)
                .map_or(0, |s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
        };
        for v in 0..h as usize {
            let (ra, ri) = (v * row_bytes(16) as usize, v * row_bytes(4) as usize);
            for x in 0..w as usize {
                let id = u(&ids_data, ri + 4 * x);
                let a = ra + 16 * x;
                if id == 0 {
                    tri.push(NO_TRIANGLE);
                    bary.push([0.0; 3]);
                    z.push(0.0);
                } else {
                    tri.push(id - 1);
                    bary.push([f(&attr_data, a), f(&attr_data, a + 4), f(&attr_data, a + 8)]);
                    z.push(f(&attr_data, a + 12));
                }
            }
        }
        Ok(VisibilityBuffer {
            triangle_id: Image::from_vec(w, h, tri)?,
            barycentrics: Image::from_vec(w, h, bary)?,
            depth: DepthImage::from_vec(w, h, z)?,
        })
    }
}

impl Renderer for WgpuRenderer {
    fn render(
        &self,
        mesh: &Mesh,
        pose: &Sim3,
        intrinsics: &Intrinsics,
    ) -> Result<Rendering, RenderError> {
        let vis = self.rasterize(mesh, pose, intrinsics)?;
        Ok(resolve(mesh, pose, intrinsics, vis, &self.shading))
    }

    fn name(&self) -> &'static str {
        "wgpu"
    }
}

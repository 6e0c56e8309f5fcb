//! CPU rasterizer: z-depth, camera-frame normals, instance ids, visible masks and contour
//! edges of posed meshes, for the simulator, LINE-2D templates and MoPR's candidate renders
//! (DESIGN §4, §5.1: the rendered edges E_r and touching boundaries O_r).
//!
//! # Conventions
//! - Pixels are sampled at their centres: pixel `(u, v)` (integers, full-image coordinates)
//!   is the ray through `((u − cx)/fx, (v − cy)/fy, 1)`, the convention of
//!   [`crate::geometry::pinhole`].
//! - Depth is z along +Z in metres (not the ray length); `0.0` means nothing was hit.
//!   It is exact per pixel: the renderer evaluates the inverse depth of each triangle's plane,
//!   which is affine in screen space, so a plane's depth matches the analytic ray–plane
//!   intersection up to f32 rounding.
//! - Coverage uses edge functions on vertex positions snapped to 1/256 px, with the top-left
//!   fill rule: a pixel centre on an edge shared by two triangles is drawn exactly once.
//! - Triangles crossing the near plane `z = near_m` ([`RenderParams::near_m`]) are clipped in
//!   camera space (and against a guard band far outside the image), never dropped.
//! - Back faces: see [`BackFaces`]. Reported normals always face the camera (for a back face of
//!   an open mesh the geometric normal is flipped).
//! - Buffers cover the render window ([`CropWindow`], default the full image), row-major;
//!   window-local pixel `(x, y)` is full-image pixel `(x0 + x, y0 + y)`. A crop is
//!   bit-identical to the same window of the full render (depth, normals, ids) because all
//!   arithmetic is done in full-image coordinates, independent of the window.
//! - The instance id of a pixel is the index of its instance in [`RenderInput::instances`];
//!   [`NO_INSTANCE`] marks the background.
//!
//! # Performance
//! [`Renderer`] owns every buffer and is resized only when a larger window or more instances
//! come: rendering into it again allocates nothing. Work is parallel with rayon over row bands
//! (triangles binned per band) when the window has at least
//! [`RenderParams::parallel_min_pixels`] pixels and the current pool has several threads.

mod buffers;
mod edges;
mod mesh;
pub mod overlay;
mod raster;
mod setup;
pub mod viz;

#[cfg(test)]
mod tests;

use nalgebra::Isometry3;

pub use mesh::{BoundingSphere, RenderMesh};

use crate::geometry::{Intrinsics, MeshError};

pub use crate::geometry::instance::{InstanceId, NO_INSTANCE};

/// Largest number of instances in one render (ids `0..MAX_INSTANCES`; the raster bins keep
/// instance indices in 16 bits).
pub const MAX_INSTANCES: usize = u16::MAX as usize;

/// Largest image width or height accepted (window-local coordinates fit `u16`; a bigger
/// request is almost certainly a bogus size).
pub const MAX_IMAGE_SIDE: u32 = 16_384;

/// Default near plane, metres: well below any working distance of the D415 (≥ 0.3 m) yet far
/// enough from 0 to keep inverse depths well conditioned.
pub const DEFAULT_NEAR_M: f64 = 0.01;

/// Default [`RenderParams::parallel_min_pixels`]: below this a render runs on the calling
/// thread (one 200×200 crop is faster serially than split across threads).
pub const DEFAULT_PARALLEL_MIN_PIXELS: usize = 160_000;

/// Errors of the renderer.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RenderError {
    /// The mesh given to [`RenderMesh::new`] is invalid.
    #[error("render mesh: {0}")]
    Mesh(#[from] MeshError),
    /// Intrinsics with non-finite or non-positive focal lengths, or non-finite centre.
    #[error("intrinsics fx={fx} fy={fy} cx={cx} cy={cy} are invalid")]
    Intrinsics {
        /// fx, px.
        fx: f64,
        /// fy, px.
        fy: f64,
        /// cx, px.
        cx: f64,
        /// cy, px.
        cy: f64,
    },
    /// Image size zero or over [`MAX_IMAGE_SIDE`].
    #[error("image size {width}x{height} is empty or over {MAX_IMAGE_SIDE} px per side")]
    ImageSize {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// The crop window is empty or not inside the image.
    #[error("crop window x0={x0} y0={y0} {width}x{height} is empty or outside the {image_width}x{image_height} image")]
    Window {
        /// Window left, px.
        x0: u32,
        /// Window top, px.
        y0: u32,
        /// Window width, px.
        width: u32,
        /// Window height, px.
        height: u32,
        /// Image width, px.
        image_width: u32,
        /// Image height, px.
        image_height: u32,
    },
    /// More instances than ids.
    #[error("{count} instances, at most {MAX_INSTANCES} per render")]
    TooManyInstances {
        /// Number of instances given.
        count: usize,
    },
    /// An instance pose has a NaN or infinite entry.
    #[error("instance {instance}: cam_t_obj is not finite")]
    NonFinitePose {
        /// Index of the instance.
        instance: usize,
    },
    /// A parameter is out of its range.
    #[error("render params: {field} = {value} is invalid ({reason})")]
    Params {
        /// Field name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is expected.
        reason: &'static str,
    },
}

/// Back-face handling.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BackFaces {
    /// Cull back faces of watertight meshes ([`RenderMesh::is_watertight`]), keep them for open
    /// meshes. Correct whenever the camera is outside every closed mesh.
    #[default]
    Auto,
    /// Always cull faces seen from behind (faster; open meshes show holes).
    Cull,
    /// Never cull (open meshes and cameras inside a mesh render correctly).
    Keep,
}

/// Neighbourhood used to find contour pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EdgeConnectivity {
    /// Left, right, up, down.
    #[default]
    Four,
    /// The 4-neighbours and the diagonals.
    Eight,
}

/// Parameters of a render.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderParams {
    /// Near clipping plane, metres (> 0); geometry with z < near_m is clipped away.
    pub near_m: f64,
    /// Back-face handling.
    pub back_faces: BackFaces,
    /// Compute camera-frame normals (off saves the resolve work when only depth/ids matter).
    pub normals: bool,
    /// Compute contour edges (flags, neighbours and per-instance edge lists).
    pub edges: bool,
    /// Neighbourhood of the edge test.
    pub connectivity: EdgeConnectivity,
    /// Windows with at least this many pixels are rendered in parallel row bands.
    pub parallel_min_pixels: usize,
}

impl Default for RenderParams {
    fn default() -> Self {
        Self {
            near_m: DEFAULT_NEAR_M,
            back_faces: BackFaces::Auto,
            normals: true,
            edges: true,
            connectivity: EdgeConnectivity::Four,
            parallel_min_pixels: DEFAULT_PARALLEL_MIN_PIXELS,
        }
    }
}

/// A window of the full image, in full-image pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CropWindow {
    /// Left column.
    pub x0: u32,
    /// Top row.
    pub y0: u32,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
}

impl CropWindow {
    /// The whole image of `k`.
    pub fn full(k: &Intrinsics) -> Self {
        Self { x0: 0, y0: 0, width: k.width, height: k.height }
    }

    /// Number of pixels.
    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

/// One posed mesh.
#[derive(Debug, Clone, Copy)]
pub struct RenderInstance<'a> {
    /// Prepared mesh.
    pub mesh: &'a RenderMesh,
    /// Pose of the model in the camera frame.
    pub cam_t_obj: Isometry3<f64>,
}

/// What to render.
#[derive(Debug, Clone, Copy)]
pub struct RenderInput<'a> {
    /// Camera intrinsics (full image).
    pub intrinsics: Intrinsics,
    /// Posed meshes; the id of an instance is its index here.
    pub instances: &'a [RenderInstance<'a>],
    /// Sub-window to render (full-image pixels); `None` renders the whole image.
    pub window: Option<CropWindow>,
}

/// Inclusive pixel rectangle, window-local coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelBox {
    /// Leftmost column.
    pub x_min: u32,
    /// Top row.
    pub y_min: u32,
    /// Rightmost column (inclusive).
    pub x_max: u32,
    /// Bottom row (inclusive).
    pub y_max: u32,
}

/// Visibility summary of one instance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct InstanceStats {
    /// Visible pixels (the size of its mask: pixels whose id is this instance).
    pub pixel_count: u32,
    /// Bounding box of the visible pixels; `None` when invisible.
    pub bbox: Option<PixelBox>,
    /// Contour pixels ([`RenderOutput::edges`]).
    pub edge_count: u32,
    /// Contour pixels touching another instance.
    pub touching_count: u32,
}

/// Flags of a contour pixel (bit set).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct EdgeFlags(pub u8);

impl EdgeFlags {
    /// A neighbour is background.
    pub const BACKGROUND: u8 = 1;
    /// A neighbour belongs to another instance (the recorded neighbour).
    pub const INSTANCE: u8 = 2;
    /// This pixel is nearer than a neighbouring pixel of the recorded neighbour instance: here
    /// this instance occludes it.
    pub const OCCLUDING: u8 = 4;
    /// This pixel is farther than a neighbouring pixel of the recorded neighbour instance:
    /// here this instance is occluded by it.
    pub const OCCLUDED: u8 = 8;
    /// Neighbours belong to two or more other instances (only the first is recorded).
    pub const SEVERAL: u8 = 16;

    /// Whether this is a contour pixel at all.
    pub fn is_edge(self) -> bool {
        self.0 & (Self::BACKGROUND | Self::INSTANCE) != 0
    }
    /// Touches background.
    pub fn touches_background(self) -> bool {
        self.0 & Self::BACKGROUND != 0
    }
    /// Touches another instance.
    pub fn touches_instance(self) -> bool {
        self.0 & Self::INSTANCE != 0
    }
    /// In front of the touching instance.
    pub fn occluding(self) -> bool {
        self.0 & Self::OCCLUDING != 0
    }
    /// Behind the touching instance.
    pub fn occluded(self) -> bool {
        self.0 & Self::OCCLUDED != 0
    }
}

/// A contour pixel of an instance: a pixel of the instance with a 4- (or 8-) neighbour inside
/// the window that is not the instance. Neighbours outside the window are unknown and never
/// make an edge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EdgePixel {
    /// Column, window-local.
    pub x: u16,
    /// Row, window-local.
    pub y: u16,
    /// The first other instance found among the neighbours (order: left, right, up, down,
    /// then diagonals), or [`NO_INSTANCE`] when only background touches.
    pub neighbour: InstanceId,
    /// What touches.
    pub flags: EdgeFlags,
}

/// Buffers of a render, window-sized, row-major.
#[derive(Debug, Clone, Default)]
pub struct RenderOutput {
    window: Option<CropWindow>,
    depth_m: Vec<f32>,
    normals: Vec<[f32; 3]>,
    instance: Vec<InstanceId>,
    edge_flags: Vec<EdgeFlags>,
    edge_neighbour: Vec<InstanceId>,
    stats: Vec<InstanceStats>,
    edge_offsets: Vec<u32>,
    edge_pixels: Vec<EdgePixel>,
    normals_valid: bool,
    edges_valid: bool,
}

impl RenderOutput {
    /// The rendered window (full-image pixels). An output never rendered has an empty window.
    pub fn window(&self) -> CropWindow {
        self.window.unwrap_or(CropWindow { x0: 0, y0: 0, width: 0, height: 0 })
    }
    /// Buffer width, px.
    pub fn width(&self) -> usize {
        self.window().width as usize
    }
    /// Buffer height, px.
    pub fn height(&self) -> usize {
        self.window().height as usize
    }
    /// Index of window-local pixel `(x, y)` in every buffer.
    #[inline]
    pub fn index(&self, x: usize, y: usize) -> usize {
        y * self.width() + x
    }
    /// Z-depth per pixel, metres; 0 = nothing.
    pub fn depth_m(&self) -> &[f32] {
        &self.depth_m
    }
    /// Unit camera-frame normals facing the camera; zero on background. Empty when
    /// [`RenderParams::normals`] was off.
    pub fn normals(&self) -> &[[f32; 3]] {
        if self.normals_valid {
            &self.normals
        } else {
            &[]
        }
    }
    /// Instance id per pixel ([`NO_INSTANCE`] = background).
    pub fn instance_ids(&self) -> &[InstanceId] {
        &self.instance
    }
    /// Edge flags per pixel (zero off contours). Empty when [`RenderParams::edges`] was off.
    pub fn edge_flags(&self) -> &[EdgeFlags] {
        if self.edges_valid {
            &self.edge_flags
        } else {
            &[]
        }
    }
    /// Touching neighbour per pixel ([`NO_INSTANCE`] if none); see [`EdgePixel::neighbour`].
    /// Empty when [`RenderParams::edges`] was off.
    pub fn edge_neighbours(&self) -> &[InstanceId] {
        if self.edges_valid {
            &self.edge_neighbour
        } else {
            &[]
        }
    }
    /// Number of instances of the last render.
    pub fn instance_count(&self) -> usize {
        self.stats.len()
    }
    /// Per-instance visibility summaries, indexed by instance id.
    pub fn stats(&self) -> &[InstanceStats] {
        &self.stats
    }
    /// Contour pixels of instance `id` in scan order (empty for an unknown id).
    pub fn edges(&self, id: usize) -> &[EdgePixel] {
        match (self.edge_offsets.get(id), self.edge_offsets.get(id + 1)) {
            (Some(&a), Some(&b)) if self.edges_valid => &self.edge_pixels[a as usize..b as usize],
            _ => &[],
        }
    }
    /// Contour pixels of instance `id` that touch instance `other` (MoPR's O_r, DESIGN §5.1).
    pub fn touching_edges(
        &self,
        id: usize,
        other: InstanceId,
    ) -> impl Iterator<Item = &EdgePixel> + '_ {
        self.edges(id).iter().filter(move |e| e.neighbour == other)
    }
    /// Visible mask of instance `id` (one bool per pixel).
    pub fn mask(&self, id: InstanceId) -> Vec<bool> {
        self.instance.iter().map(|&i| i == id).collect()
    }
    /// Bytes reserved by the buffers (capacities), to check that reuse does not grow them.
    pub fn reserved_bytes(&self) -> usize {
        use std::mem::size_of;
        self.depth_m.capacity() * size_of::<f32>()
            + self.normals.capacity() * size_of::<[f32; 3]>()
            + self.instance.capacity() * size_of::<InstanceId>()
            + self.edge_flags.capacity() * size_of::<EdgeFlags>()
            + self.edge_neighbour.capacity() * size_of::<InstanceId>()
            + self.stats.capacity() * size_of::<InstanceStats>()
            + self.edge_offsets.capacity() * size_of::<u32>()
            + self.edge_pixels.capacity() * size_of::<EdgePixel>()
    }
}

/// Reusable rendering workspace: output buffers plus per-instance and per-band scratch.
#[derive(Debug, Default)]
pub struct Renderer {
    out: RenderOutput,
    work: raster::Workspace,
}

impl Renderer {
    /// An empty workspace (buffers grow on first use).
    pub fn new() -> Self {
        Self::default()
    }

    /// Renders into the workspace and returns the buffers. Allocates only when the window or
    /// the instance count (or a mesh's size) exceeds what earlier calls needed.
    ///
    /// # Errors
    /// Invalid intrinsics, image size, window, pose or parameters; too many instances.
    pub fn render(
        &mut self,
        input: &RenderInput<'_>,
        params: &RenderParams,
    ) -> Result<&RenderOutput, RenderError> {
        let window = validate(input, params)?;
        raster::render(&mut self.work, &mut self.out, input, window, params);
        Ok(&self.out)
    }

    /// The buffers of the last render.
    pub fn output(&self) -> &RenderOutput {
        &self.out
    }

    /// Bytes reserved by the output buffers and scratch (capacities).
    pub fn reserved_bytes(&self) -> usize {
        self.out.reserved_bytes() + self.work.reserved_bytes()
    }
}

/// Renders once into fresh buffers (convenience; use a [`Renderer`] in loops).
///
/// # Errors
/// As [`Renderer::render`].
pub fn run(input: &RenderInput<'_>, params: &RenderParams) -> Result<RenderOutput, RenderError> {
    let mut r = Renderer::new();
    r.render(input, params)?;
    Ok(r.out)
}

fn validate(input: &RenderInput<'_>, params: &RenderParams) -> Result<CropWindow, RenderError> {
    let k = &input.intrinsics;
    let focal_ok = k.fx.is_finite() && k.fy.is_finite() && k.fx > 0.0 && k.fy > 0.0;
    let centre_ok = k.cx.is_finite() && k.cy.is_finite();
    if !(focal_ok && centre_ok) {
        return Err(RenderError::Intrinsics { fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy });
    }
    if k.width == 0 || k.height == 0 || k.width > MAX_IMAGE_SIDE || k.height > MAX_IMAGE_SIDE {
        return Err(RenderError::ImageSize { width: k.width, height: k.height });
    }
    let w = input.window.unwrap_or(CropWindow::full(k));
    let inside = w.width > 0
        && w.height > 0
        && u64::from(w.x0) + u64::from(w.width) <= u64::from(k.width)
        && u64::from(w.y0) + u64::from(w.height) <= u64::from(k.height);
    if !inside {
        return Err(RenderError::Window {
            x0: w.x0,
            y0: w.y0,
            width: w.width,
            height: w.height,
            image_width: k.width,
            image_height: k.height,
        });
    }
    if input.instances.len() > MAX_INSTANCES {
        return Err(RenderError::TooManyInstances { count: input.instances.len() });
    }
    if let Some(i) = input.instances.iter().position(|inst| {
        let p = &inst.cam_t_obj;
        !(p.translation.vector.iter().all(|c| c.is_finite())
            && p.rotation.coords.iter().all(|c| c.is_finite()))
    }) {
        return Err(RenderError::NonFinitePose { instance: i });
    }
    if !(params.near_m.is_finite() && params.near_m > 0.0) {
        return Err(RenderError::Params {
            field: "near_m",
            value: params.near_m,
            reason: "must be finite and > 0",
        });
    }
    Ok(w)
}

//! Images and visibility from a [`RaycastScene`] and a [`Camera`]: depth / face-id /
//! barycentric / normal images, the visible set M^vis of the paper's Eq. 16 (faces hit first by
//! at least one camera ray through a tissue pixel, with a segmentation mask and a pixel stride),
//! and picking (an image point labelled by the user → a material point on the surface).
//!
//! Rays are cast in parallel (rayon); each pixel's result depends on that pixel alone, so the
//! output is the same for any number of threads.
use nalgebra::Vector3;
use rayon::prelude::*;

use super::scene::PreparedRay;
use super::{Camera, CameraRay, Hit, RaycastError, RaycastScene};

/// Face id of a pixel whose ray hits nothing.
pub const MISS: i64 = -1;

/// The pixels sampled with a stride s: rows 0, s, 2s, … and columns 0, s, 2s, … of the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelGrid {
    /// Pixel stride (≥ 1).
    pub stride: usize,
    /// Sampled rows: ⌈height / stride⌉.
    pub rows: usize,
    /// Sampled columns: ⌈width / stride⌉.
    pub cols: usize,
}

impl PixelGrid {
    /// The grid of `camera`'s image at `stride`.
    ///
    /// # Errors
    /// [`RaycastError::InvalidArgument`] when `stride` is 0.
    pub fn new(camera: &Camera, stride: usize) -> Result<Self, RaycastError> {
        if stride == 0 {
            return Err(RaycastError::InvalidArgument(
                "stride must be at least 1".into(),
            ));
        }
        Ok(Self {
            stride,
            rows: camera.height().div_ceil(stride),
            cols: camera.width().div_ceil(stride),
        })
    }

    /// Number of sampled pixels.
    pub fn len(&self) -> usize {
        self.rows * self.cols
    }

    /// Whether the grid is empty (never, for a valid camera).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Image pixel (row, col) of grid sample `k` (row-major).
    pub fn pixel(&self, k: usize) -> (usize, usize) {
        ((k / self.cols) * self.stride, (k % self.cols) * self.stride)
    }
}

/// Per-pixel first hits of a camera's rays, row-major over a [`PixelGrid`]: element (a, b)
/// belongs to image pixel (a·stride, b·stride), whose ray passes through (u, v) = (b·stride,
/// a·stride).
#[derive(Debug, Clone, PartialEq)]
pub struct RenderResult {
    /// The sampled pixels.
    pub grid: PixelGrid,
    /// Camera-frame z of the hit (m); +∞ on a miss.
    pub depth: Vec<f64>,
    /// Surface face id (index into `surface_faces`); [`MISS`] on a miss.
    pub face: Vec<i64>,
    /// Barycentric weights of the face's vertices; NaN on a miss.
    pub barycentric: Vec<[f64; 3]>,
    /// Outward unit normal of the hit face at the current state (world frame); NaN on a miss.
    pub normal: Vec<[f64; 3]>,
}

impl RenderResult {
    /// Number of pixels that hit the surface.
    pub fn hit_count(&self) -> usize {
        self.face.iter().filter(|&&f| f != MISS).count()
    }
}

/// A surface point picked through an image point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pick {
    /// Surface face id.
    pub face: usize,
    /// Barycentric weights of the face's vertices.
    pub barycentric: [f64; 3],
    /// The point Σ bₖ xₖ on the deformed surface (m, world frame).
    pub point: Vector3<f64>,
    /// Its camera-frame depth (m).
    pub depth: f64,
}

impl RaycastScene {
    /// First hit of a camera ray (see [`CameraRay`]: t is the depth).
    pub fn cast_camera_ray(&self, ray: &CameraRay) -> Option<Hit> {
        self.cast_camera_ray_before(ray, f64::MAX)
    }

    /// First hit of a camera ray at depth < `max_depth` (m).
    pub fn cast_camera_ray_before(&self, ray: &CameraRay, max_depth: f64) -> Option<Hit> {
        let prepared = PreparedRay::new(
            [ray.origin.x, ray.origin.y, ray.origin.z].into(),
            [ray.direction.x, ray.direction.y, ray.direction.z].into(),
        );
        self.cast_prepared(&prepared, max_depth)
    }

    /// First hits through the pixels of `camera` at `stride` (1 = every pixel), in parallel.
    ///
    /// # Errors
    /// [`RaycastError::InvalidArgument`] when `stride` is 0.
    pub fn render(&self, camera: &Camera, stride: usize) -> Result<RenderResult, RaycastError> {
        let grid = PixelGrid::new(camera, stride)?;
        let n = grid.len();
        // Zeroed allocations are lazily mapped; every entry is written by the parallel loop.
        let mut out = RenderResult {
            grid,
            depth: vec![0.0; n],
            face: vec![0; n],
            barycentric: vec![[0.0; 3]; n],
            normal: vec![[0.0; 3]; n],
        };
        let cols = grid.cols;
        out.depth
            .par_chunks_mut(cols)
            .zip(out.face.par_chunks_mut(cols))
            .zip(out.barycentric.par_chunks_mut(cols))
            .zip(out.normal.par_chunks_mut(cols))
            .enumerate()
            .for_each(|(a, (((depth, face), bary), normal))| {
                for b in 0..cols {
                    let ray = camera.pixel_ray(a * grid.stride, b * grid.stride);
                    if let Some(hit) = self.cast_camera_ray(&ray) {
                        depth[b] = hit.t;
                        face[b] = hit.face as i64;
                        bary[b] = hit.barycentric;
                        let n = self.normal(hit.face);
                        normal[b] = [n.x, n.y, n.z];
                    } else {
                        depth[b] = f64::INFINITY;
                        face[b] = MISS;
                        bary[b] = [f64::NAN; 3];
                        normal[b] = [f64::NAN; 3];
                    }
                }
            });
        Ok(out)
    }

    /// M^vis: `true` for each surface face hit first by at least one ray through a sampled pixel
    /// (rows and columns 0, s, 2s, … at stride s) that is set in `mask` (row-major height ×
    /// width; `None` = every pixel). A camera that sees nothing gives all `false`.
    ///
    /// # Errors
    /// [`RaycastError::InvalidArgument`] when `stride` is 0; [`RaycastError::InvalidMask`] when
    /// the mask does not have width × height entries.
    pub fn visible_faces(
        &self,
        camera: &Camera,
        mask: Option<&[bool]>,
        stride: usize,
    ) -> Result<Vec<bool>, RaycastError> {
        let grid = PixelGrid::new(camera, stride)?;
        let width = camera.width();
        if let Some(mask) = mask {
            if mask.len() != width * camera.height() {
                return Err(RaycastError::InvalidMask(format!(
                    "mask has {} pixels, the camera image has {} × {} = {}",
                    mask.len(),
                    camera.height(),
                    width,
                    width * camera.height()
                )));
            }
        }
        let hits: Vec<u32> = (0..grid.len())
            .into_par_iter()
            .with_min_len(64)
            .filter_map(|k| {
                let (row, col) = grid.pixel(k);
                if mask.is_some_and(|m| !m[row * width + col]) {
                    return None;
                }
                self.cast_camera_ray(&camera.pixel_ray(row, col))
                    .map(|hit| hit.face as u32)
            })
            .collect();
        let mut visible = vec![false; self.n_faces()];
        for face in hits {
            visible[face as usize] = true;
        }
        Ok(visible)
    }

    /// The surface point seen through image point (u, v) (pixels, sub-pixel allowed; pixel (row
    /// i, column j) is (u, v) = (j, i)), or `None` when that ray misses the surface.
    ///
    /// # Errors
    /// [`RaycastError::InvalidArgument`] for a non-finite image point.
    pub fn pick(&self, camera: &Camera, u: f64, v: f64) -> Result<Option<Pick>, RaycastError> {
        if !(u.is_finite() && v.is_finite()) {
            return Err(RaycastError::InvalidArgument(format!(
                "pixel ({u}, {v}) is not finite"
            )));
        }
        Ok(self.cast_camera_ray(&camera.ray(u, v)).map(|hit| Pick {
            face: hit.face,
            barycentric: hit.barycentric,
            point: self.point(hit.face, &hit.barycentric),
            depth: hit.t,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::box_mesh;
    use nalgebra::Matrix3;

    #[test]
    fn stride_grid_covers_the_image() {
        let k = Matrix3::new(100.0, 0.0, 4.5, 0.0, 100.0, 3.5, 0.0, 0.0, 1.0);
        let cam = Camera::look_at(
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::zeros(),
            Vector3::y(),
            k,
            10,
            7,
        )
        .unwrap();
        let grid = PixelGrid::new(&cam, 4).unwrap();
        assert_eq!((grid.rows, grid.cols), (2, 3));
        assert_eq!(grid.pixel(5), (4, 8));
        assert!(PixelGrid::new(&cam, 0).is_err());
    }

    #[test]
    fn camera_looking_away_sees_nothing() {
        let mesh = box_mesh([0.02, 0.02, 0.01], 0.005).unwrap();
        let scene = RaycastScene::new(&mesh);
        let k = Matrix3::new(100.0, 0.0, 31.5, 0.0, 100.0, 23.5, 0.0, 0.0, 1.0);
        let cam = Camera::look_at(
            Vector3::new(0.01, 0.01, 0.1),
            Vector3::new(0.01, 0.01, 0.2),
            Vector3::y(),
            k,
            64,
            48,
        )
        .unwrap();
        let image = scene.render(&cam, 1).unwrap();
        assert_eq!(image.hit_count(), 0);
        assert!(image.depth.iter().all(|d| *d == f64::INFINITY));
        assert!(!scene.visible_faces(&cam, None, 4).unwrap().contains(&true));
        assert!(scene.pick(&cam, 31.5, 23.5).unwrap().is_none());
        let wrong = vec![true; 10];
        assert!(matches!(
            scene.visible_faces(&cam, Some(&wrong), 4),
            Err(RaycastError::InvalidMask(_))
        ));
    }
}

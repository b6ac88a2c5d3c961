//! The simulated stereo endoscope: a textured, Lambertian-shaded, noisy RGB pair of a
//! [`RaycastScene`], with tool occluders in front of the tissue and the ground truth of every
//! pixel (depth, face, tool and marker masks). Used by the perception tests and the simulated
//! world (DESIGN.md §7).
use nalgebra::Vector3;
use rayon::prelude::*;

use super::render::MISS;
use super::{Camera, Cylinder, RaycastError, RaycastScene, SensorNoise, Shading, SurfaceTexture};

/// One eye's image and its ground truth, row-major height × width.
#[derive(Debug, Clone, PartialEq)]
pub struct EyeImage {
    /// Image width (pixels).
    pub width: usize,
    /// Image height (pixels).
    pub height: usize,
    /// 8-bit RGB, 3 values per pixel.
    pub rgb: Vec<u8>,
    /// Camera-frame depth (m) of what the pixel sees (tissue or tool); +∞ for the background.
    pub depth: Vec<f64>,
    /// Tissue face seen by the pixel; [`MISS`] where the tool or the background is seen.
    pub face: Vec<i64>,
    /// Whether the pixel sees a tool (an occluder in front of any tissue).
    pub tool: Vec<bool>,
    /// Whether the pixel sees marker paint on the tissue.
    pub marker: Vec<bool>,
}

/// A rendered stereo pair.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoFrame {
    /// Left eye.
    pub left: EyeImage,
    /// Right eye.
    pub right: EyeImage,
    /// Position of the light (m, world): midway between the two camera centres.
    pub light: Vector3<f64>,
}

/// Renderer of the simulated endoscope: texture, light and sensor.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StereoRenderer {
    texture: SurfaceTexture,
    shading: Shading,
    noise: SensorNoise,
}

impl StereoRenderer {
    /// A renderer with the given texture, shading and sensor noise.
    ///
    /// # Errors
    /// [`RaycastError::InvalidArgument`] when any of the settings is out of range.
    pub fn new(
        texture: SurfaceTexture,
        shading: Shading,
        noise: SensorNoise,
    ) -> Result<Self, RaycastError> {
        texture.validate()?;
        shading.validate()?;
        noise.validate()?;
        Ok(Self {
            texture,
            shading,
            noise,
        })
    }

    /// The tissue texture.
    pub fn texture(&self) -> &SurfaceTexture {
        &self.texture
    }

    /// The light model.
    pub fn shading(&self) -> &Shading {
        &self.shading
    }

    /// The sensor noise.
    pub fn noise(&self) -> &SensorNoise {
        &self.noise
    }

    /// Renders `scene` through the `left` and `right` cameras with `tools` in front, the light
    /// at the endoscope tip (midway between the camera centres). `frame` numbers the exposure:
    /// the same (seed, frame) gives the same noise.
    pub fn render(
        &self,
        scene: &RaycastScene,
        left: &Camera,
        right: &Camera,
        tools: &[Cylinder],
        frame: u64,
    ) -> StereoFrame {
        let light = (left.centre() + right.centre()) / 2.0;
        StereoFrame {
            left: self.render_eye(scene, left, &light, tools, frame, 0),
            right: self.render_eye(scene, right, &light, tools, frame, 1),
            light,
        }
    }

    /// One eye: `camera` sees `scene` and `tools`, lit from `light` (m, world); `eye` (0 left,
    /// 1 right) and `frame` select the noise samples.
    pub fn render_eye(
        &self,
        scene: &RaycastScene,
        camera: &Camera,
        light: &Vector3<f64>,
        tools: &[Cylinder],
        frame: u64,
        eye: u64,
    ) -> EyeImage {
        let (width, height) = (camera.width(), camera.height());
        let n = width * height;
        let mut image = EyeImage {
            width,
            height,
            rgb: vec![0; 3 * n],
            depth: vec![f64::INFINITY; n],
            face: vec![MISS; n],
            tool: vec![false; n],
            marker: vec![false; n],
        };
        image
            .rgb
            .par_chunks_mut(3 * width)
            .zip(image.depth.par_chunks_mut(width))
            .zip(image.face.par_chunks_mut(width))
            .zip(image.tool.par_chunks_mut(width))
            .zip(image.marker.par_chunks_mut(width))
            .enumerate()
            .for_each(|(row, ((((rgb, depth), face), tool), marker))| {
                for col in 0..width {
                    let ray = camera.pixel_ray(row, col);
                    let tool_hit = tools
                        .iter()
                        .filter_map(|c| c.intersect(&ray.origin, &ray.direction))
                        .min_by(|a, b| a.t.total_cmp(&b.t));
                    let max_t = tool_hit.map_or(f64::MAX, |h| h.t);
                    let tissue = scene.cast_camera_ray_before(&ray, max_t);
                    let color = if let Some(hit) = tissue {
                        depth[col] = hit.t;
                        face[col] = hit.face as i64;
                        let material = scene.material_point(hit.face, &hit.barycentric);
                        let (albedo, paint) = self.texture.albedo(&material);
                        marker[col] = paint;
                        let point = scene.point(hit.face, &hit.barycentric);
                        self.shading
                            .shade(&albedo, &point, &scene.normal(hit.face), light)
                    } else if let Some(hit) = tool_hit {
                        depth[col] = hit.t;
                        tool[col] = true;
                        let point = ray.origin + ray.direction * hit.t;
                        self.shading
                            .shade(&self.shading.tool_color, &point, &hit.normal, light)
                    } else {
                        self.shading.background
                    };
                    let pixel = row * width + col;
                    for (c, value) in color.iter().enumerate() {
                        let noise = self.noise.sample(frame, eye, pixel, c);
                        rgb[3 * col + c] = self.noise.quantise(*value, noise);
                    }
                }
            });
        image
    }
}

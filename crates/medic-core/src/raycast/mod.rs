//! Camera, ray casting, visibility and rendering of the deforming surface (paper §IV-C, Eq. 16;
//! DESIGN.md §2, §4 "Visibility", §7).
//!
//! [`Camera`] is the OpenCV pinhole (x right, y down, z forward, pose `world_from_camera`, pixel
//! (row i, column j) centred at (u, v) = (j, i), depth = camera-frame z). [`RaycastScene`] keeps
//! a parry3d BVH over the surface triangles at the current state (refit, or rebuilt when the
//! refit degrades) and answers first-hit queries: [`RaycastScene::render`] (depth / face /
//! barycentric / normal images), [`RaycastScene::visible_faces`] (M^vis with a segmentation mask
//! and a pixel stride) and [`RaycastScene::pick`]. [`StereoRenderer`] is the simulated
//! endoscope: speckled tissue with a blue marker band painted in material coordinates,
//! Lambertian light at the camera, seeded sensor noise and [`Cylinder`] tool occluders.
mod camera;
mod endoscope;
mod error;
mod occluder;
mod render;
mod scene;
mod shading;
mod texture;

pub use camera::{Camera, CameraRay, MAX_IMAGE_SIDE, ROTATION_TOLERANCE};
pub use endoscope::{EyeImage, StereoFrame, StereoRenderer};
pub use error::RaycastError;
pub use occluder::{Cylinder, OccluderHit};
pub use render::{Pick, PixelGrid, RenderResult, MISS};
pub use scene::{Hit, RaycastScene, UpdateKind, DEFAULT_REBUILD_RATIO};
pub use shading::{SensorNoise, Shading};
pub use texture::{MarkerBand, SurfaceTexture};

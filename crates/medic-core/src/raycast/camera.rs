//! The OpenCV pinhole camera (DESIGN.md §2): x right, y down, z forward; pose as the 4×4
//! `world_from_camera`; pixel (row i, column j) has its centre at the image point (u, v) = (j, i);
//! sizes are (width, height); depth is the camera-frame z.
use nalgebra::{Matrix3, Matrix4, Vector2, Vector3};

use super::RaycastError;

/// Largest accepted image side (pixels); larger sizes are almost certainly a unit mistake.
pub const MAX_IMAGE_SIDE: usize = 1 << 15;

/// Tolerance on the orthonormality of a given rotation (max |RᵀR − I|); within it the rotation
/// is re-orthonormalised, beyond it the pose is rejected.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// An OpenCV pinhole camera: intrinsics `K` (pixels), image size and pose `world_from_camera`
/// (metres). Immutable once built; every constructor validates its input.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    k: Matrix3<f64>,
    k_inv: Matrix3<f64>,
    width: usize,
    height: usize,
    /// Rotation of `world_from_camera`: its columns are the camera axes in the world frame.
    rotation: Matrix3<f64>,
    /// Camera centre in the world frame (m), the translation of `world_from_camera`.
    centre: Vector3<f64>,
}

/// A camera ray in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraRay {
    /// The camera centre (m, world frame).
    pub origin: Vector3<f64>,
    /// Direction in the world frame, scaled so that its camera-frame z component is 1: the ray
    /// parameter t of a point `origin + t·direction` is that point's depth (m).
    pub direction: Vector3<f64>,
}

impl Camera {
    /// A camera with intrinsics `k` (3×3, pixels: `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`), image
    /// `width` × `height` pixels and pose `world_from_camera` (4×4 rigid transform, metres).
    ///
    /// A rotation within [`ROTATION_TOLERANCE`] of orthonormal is re-orthonormalised (nearest
    /// rotation), so the stored pose is exactly rigid.
    ///
    /// # Errors
    /// [`RaycastError::InvalidCamera`] for non-finite intrinsics, fx or fy ≤ 0, a last row other
    /// than (0, 0, 1), a zero or too large size; [`RaycastError::InvalidPose`] for a non-finite
    /// pose, a last row other than (0, 0, 0, 1), or a block that is not a proper rotation.
    pub fn new(
        k: Matrix3<f64>,
        width: usize,
        height: usize,
        world_from_camera: Matrix4<f64>,
    ) -> Result<Self, RaycastError> {
        check_intrinsics(&k, width, height)?;
        let (rotation, centre) = check_pose(&world_from_camera)?;
        Self::from_parts(k, width, height, rotation, centre)
    }

    /// A camera at `eye` looking at `target` (both m, world frame), with `up` (world frame) the
    /// direction that appears upwards in the image (camera −y); intrinsics and size as in
    /// [`Camera::new`].
    ///
    /// # Errors
    /// [`RaycastError::InvalidPose`] for non-finite vectors, `eye == target`, or `up` parallel to
    /// the viewing direction; intrinsics errors as in [`Camera::new`].
    pub fn look_at(
        eye: Vector3<f64>,
        target: Vector3<f64>,
        up: Vector3<f64>,
        k: Matrix3<f64>,
        width: usize,
        height: usize,
    ) -> Result<Self, RaycastError> {
        check_intrinsics(&k, width, height)?;
        for (name, v) in [("eye", eye), ("target", target), ("up", up)] {
            if !v.iter().all(|c| c.is_finite()) {
                return Err(pose(format!("look_at: {name} has a non-finite coordinate")));
            }
        }
        let forward = target - eye;
        let distance = forward.norm();
        let scale = eye.norm().max(target.norm()).max(1.0);
        if distance <= 1e-12 * scale {
            return Err(pose("look_at: eye and target coincide".into()));
        }
        let z = forward / distance;
        let x = z.cross(&up);
        if up.norm() == 0.0 || x.norm() <= 1e-9 * up.norm() {
            return Err(pose(
                "look_at: up is zero or parallel to the viewing direction".into(),
            ));
        }
        let x = x.normalize();
        let y = z.cross(&x);
        let rotation = Matrix3::from_columns(&[x, y, z]);
        Self::from_parts(k, width, height, rotation, eye)
    }

    fn from_parts(
        k: Matrix3<f64>,
        width: usize,
        height: usize,
        rotation: Matrix3<f64>,
        centre: Vector3<f64>,
    ) -> Result<Self, RaycastError> {
        let k_inv = k
            .try_inverse()
            .ok_or_else(|| camera("intrinsics K are singular".into()))?;
        Ok(Self {
            k,
            k_inv,
            width,
            height,
            rotation,
            centre,
        })
    }

    /// The right eye of a rectified stereo pair of which `self` is the left eye: the same
    /// intrinsics and orientation, its centre moved by `baseline` metres along this camera's +x
    /// (the OpenCV convention: the right camera sits at x = +baseline in the left camera frame).
    ///
    /// # Errors
    /// [`RaycastError::InvalidArgument`] for a non-finite or zero baseline.
    pub fn stereo_right(&self, baseline: f64) -> Result<Self, RaycastError> {
        if !baseline.is_finite() || baseline == 0.0 {
            return Err(RaycastError::InvalidArgument(format!(
                "stereo baseline must be finite and non-zero, got {baseline}"
            )));
        }
        let mut right = self.clone();
        right.centre += self.rotation.column(0) * baseline;
        Ok(right)
    }

    /// Intrinsics K (pixels).
    pub fn intrinsics(&self) -> &Matrix3<f64> {
        &self.k
    }

    /// Image width (pixels, the number of columns).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Image height (pixels, the number of rows).
    pub fn height(&self) -> usize {
        self.height
    }

    /// The pose `world_from_camera` (4×4, metres): maps camera-frame points to the world frame.
    pub fn world_from_camera(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.centre);
        m
    }

    /// Rotation of `world_from_camera`: columns are the camera x, y, z axes in the world frame.
    pub fn rotation(&self) -> &Matrix3<f64> {
        &self.rotation
    }

    /// Camera centre (m, world frame).
    pub fn centre(&self) -> &Vector3<f64> {
        &self.centre
    }

    /// The viewing direction (camera +z) in the world frame, unit.
    pub fn forward(&self) -> Vector3<f64> {
        self.rotation.column(2).into_owned()
    }

    /// A world point (m) in the camera frame (m).
    pub fn to_camera(&self, point: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.transpose() * (point - self.centre)
    }

    /// Image point (u, v) in pixels of a world point (m), or `None` when the point is not in
    /// front of the camera (camera-frame z ≤ 0). Points outside the image still project.
    pub fn project(&self, point: &Vector3<f64>) -> Option<Vector2<f64>> {
        let p = self.to_camera(point);
        if p.z <= 0.0 {
            return None;
        }
        let q = self.k * p;
        Some(Vector2::new(q.x / q.z, q.y / q.z))
    }

    /// The ray through image point (u, v) (pixels): origin at the camera centre, direction
    /// scaled to unit camera-frame z (see [`CameraRay`]).
    pub fn ray(&self, u: f64, v: f64) -> CameraRay {
        let d = self.k_inv * Vector3::new(u, v, 1.0);
        // K⁻¹ of an upper-triangular K with K₃₃ = 1 keeps z = 1 up to rounding; make it exact.
        let d = Vector3::new(d.x / d.z, d.y / d.z, 1.0);
        CameraRay {
            origin: self.centre,
            direction: self.rotation * d,
        }
    }

    /// The ray through the centre of pixel (row, col), i.e. image point (u, v) = (col, row).
    pub fn pixel_ray(&self, row: usize, col: usize) -> CameraRay {
        self.ray(col as f64, row as f64)
    }

    /// Unit direction (world frame) of the ray through image point (u, v) (pixels).
    pub fn unit_direction(&self, u: f64, v: f64) -> Vector3<f64> {
        self.ray(u, v).direction.normalize()
    }
}

fn camera(message: String) -> RaycastError {
    RaycastError::InvalidCamera(message)
}

fn pose(message: String) -> RaycastError {
    RaycastError::InvalidPose(message)
}

fn check_intrinsics(k: &Matrix3<f64>, width: usize, height: usize) -> Result<(), RaycastError> {
    if let Some(i) = k.iter().position(|v| !v.is_finite()) {
        // nalgebra stores column-major: flat index i is (row i % 3, column i / 3).
        return Err(camera(format!(
            "intrinsics K[{}, {}] is not finite",
            i % 3,
            i / 3
        )));
    }
    let (fx, fy) = (k[(0, 0)], k[(1, 1)]);
    if !(fx > 0.0 && fy > 0.0) {
        return Err(camera(format!(
            "focal lengths must be > 0 pixels, got fx = {fx}, fy = {fy}"
        )));
    }
    let tol = 1e-9 * fx.max(fy);
    let lower = [k[(1, 0)], k[(2, 0)], k[(2, 1)]];
    if lower.iter().any(|v| v.abs() > tol) || (k[(2, 2)] - 1.0).abs() > 1e-9 {
        return Err(camera(format!(
            "intrinsics must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got rows 2-3 \
             [{}, {}, {}], [{}, {}, {}]",
            k[(1, 0)],
            k[(1, 1)],
            k[(1, 2)],
            k[(2, 0)],
            k[(2, 1)],
            k[(2, 2)]
        )));
    }
    if width == 0 || height == 0 || width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        return Err(camera(format!(
            "image size (width, height) = ({width}, {height}) must be in 1..={MAX_IMAGE_SIDE}"
        )));
    }
    Ok(())
}

fn check_pose(m: &Matrix4<f64>) -> Result<(Matrix3<f64>, Vector3<f64>), RaycastError> {
    if let Some(i) = m.iter().position(|v| !v.is_finite()) {
        return Err(pose(format!(
            "world_from_camera[{}, {}] is not finite",
            i % 4,
            i / 4
        )));
    }
    let last = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
    if last[..3].iter().any(|v| v.abs() > 1e-9) || (last[3] - 1.0).abs() > 1e-9 {
        return Err(pose(format!(
            "world_from_camera must end with the row (0, 0, 0, 1), got {last:?}"
        )));
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let error = (r.transpose() * r - Matrix3::identity()).abs().max();
    if error > ROTATION_TOLERANCE || r.determinant() <= 0.0 {
        return Err(pose(format!(
            "world_from_camera's 3×3 block is not a rotation (max |RᵀR − I| = {error:.2e}, \
             det = {:.6})",
            r.determinant()
        )));
    }
    let svd = r.svd(true, true);
    let (u, v_t) = (svd.u.expect("requested"), svd.v_t.expect("requested"));
    let rotation = u * v_t;
    Ok((rotation, m.fixed_view::<3, 1>(0, 3).into_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn k() -> Matrix3<f64> {
        Matrix3::new(560.0, 0.0, 319.5, 0.0, 560.0, 239.5, 0.0, 0.0, 1.0)
    }

    #[test]
    fn project_inverts_ray() {
        let cam = Camera::look_at(
            Vector3::new(0.01, -0.02, 0.1),
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            k(),
            640,
            480,
        )
        .unwrap();
        let ray = cam.ray(100.25, 400.5);
        let point = ray.origin + ray.direction * 0.07;
        let uv = cam.project(&point).unwrap();
        assert_relative_eq!(uv, Vector2::new(100.25, 400.5), epsilon = 1e-9);
        assert_relative_eq!(cam.to_camera(&point).z, 0.07, epsilon = 1e-15);
    }

    #[test]
    fn look_at_down_keeps_world_x_to_the_right() {
        let cam = Camera::look_at(
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::zeros(),
            Vector3::y(),
            k(),
            640,
            480,
        )
        .unwrap();
        assert_relative_eq!(cam.rotation().column(0).into_owned(), Vector3::x());
        assert_relative_eq!(cam.rotation().column(1).into_owned(), -Vector3::y());
        assert_relative_eq!(cam.forward(), -Vector3::z());
        // Principal point: the image point of the target.
        let uv = cam.project(&Vector3::zeros()).unwrap();
        assert_relative_eq!(uv, Vector2::new(319.5, 239.5), epsilon = 1e-12);
        assert!(cam.project(&Vector3::new(0.0, 0.0, 2.0)).is_none());
    }

    #[test]
    fn pose_round_trips_and_is_validated() {
        let mut m = Matrix4::identity();
        m[(0, 3)] = 0.5;
        let cam = Camera::new(k(), 64, 48, m).unwrap();
        assert_relative_eq!(cam.world_from_camera(), m);
        m[(0, 0)] = 2.0;
        assert!(matches!(
            Camera::new(k(), 64, 48, m),
            Err(RaycastError::InvalidPose(_))
        ));
        let mut bad_k = k();
        bad_k[(0, 0)] = f64::NAN;
        assert!(matches!(
            Camera::new(bad_k, 64, 48, Matrix4::identity()),
            Err(RaycastError::InvalidCamera(_))
        ));
        assert!(Camera::new(k(), 0, 48, Matrix4::identity()).is_err());
    }

    #[test]
    fn stereo_right_moves_along_camera_x() {
        let cam = Camera::look_at(
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::zeros(),
            Vector3::y(),
            k(),
            640,
            480,
        )
        .unwrap();
        let right = cam.stereo_right(0.005).unwrap();
        assert_relative_eq!(right.centre(), &Vector3::new(0.005, 0.0, 1.0));
        // A point at depth Z has disparity fx·b/Z between the two eyes.
        let p = Vector3::new(0.01, 0.02, 0.0);
        let (l, r) = (cam.project(&p).unwrap(), right.project(&p).unwrap());
        assert_relative_eq!(l.x - r.x, 560.0 * 0.005 / 1.0, epsilon = 1e-9);
        assert_relative_eq!(l.y, r.y, epsilon = 1e-12);
    }
}

//! Bindings of `medic_core::raycast`: `Camera`, `RaycastScene`, `RenderResult`, `Cylinder`,
//! `StereoRenderer`, `StereoFrame` and the one-shot `raycast` / `visible_faces`. Every array
//! argument that is malformed raises `GeometryError`; ray casting runs without the GIL.
use medic_core::raycast::{
    Camera, Cylinder, EyeImage, MarkerBand, RaycastScene, RenderResult, SensorNoise, Shading,
    StereoFrame, StereoRenderer, SurfaceTexture, DEFAULT_REBUILD_RATIO,
};
use nalgebra::{Matrix3, Matrix4, Vector3};
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::arrays::{self, Arg};
use crate::error::detached;
use crate::exceptions::GEOMETRY_ERROR;
use crate::mesh::PyTetMesh;

/// Values (row-major) and shape of `obj` as float64; booleans, complex numbers, text or
/// objects raise GeometryError.
fn real_array(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<f64>, Vec<usize>)> {
    arrays::raw_reals(obj, name, Arg::Geometry)
}

fn shape_error(name: &str, want: &str, shape: &[usize]) -> PyErr {
    GEOMETRY_ERROR.err(format!("{name} must have shape {want}, got {shape:?}"))
}

fn finite(values: &[f64], name: &str) -> PyResult<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => {
            Err(GEOMETRY_ERROR.err(format!("{name} has a non-finite value at flat index {i}")))
        }
        None => Ok(()),
    }
}

fn matrix3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Matrix3<f64>> {
    let (v, shape) = real_array(obj, name)?;
    if shape != [3, 3] {
        return Err(shape_error(name, "(3, 3)", &shape));
    }
    Ok(Matrix3::from_row_slice(&v))
}

fn matrix4(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Matrix4<f64>> {
    let (v, shape) = real_array(obj, name)?;
    if shape != [4, 4] {
        return Err(shape_error(name, "(4, 4)", &shape));
    }
    Ok(Matrix4::from_row_slice(&v))
}

fn vector3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vector3<f64>> {
    let (v, shape) = real_array(obj, name)?;
    if shape != [3] {
        return Err(shape_error(name, "(3,)", &shape));
    }
    finite(&v, name)?;
    Ok(Vector3::new(v[0], v[1], v[2]))
}

fn color(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<[f64; 3]> {
    let v = vector3(obj, name)?;
    Ok([v.x, v.y, v.z])
}

/// Rows of an (N, K) array; finiteness is checked by the caller or the core.
fn rows<const K: usize>(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<[f64; K]>> {
    let (v, shape) = real_array(obj, name)?;
    if shape.len() != 2 || shape[1] != K {
        return Err(shape_error(name, &format!("(N, {K})"), &shape));
    }
    Ok(v.chunks_exact(K)
        .map(|c| std::array::from_fn(|i| c[i]))
        .collect())
}

/// A state x (N, 3) in metres; its length and finiteness are checked by the core.
fn state(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Vector3<f64>>> {
    Ok(rows::<3>(obj, "x")?
        .into_iter()
        .map(|r| Vector3::new(r[0], r[1], r[2]))
        .collect())
}

fn f64_image<'py>(py: Python<'py>, v: Vec<f64>, shape: &[usize]) -> PyResult<Py<PyAny>> {
    Ok(PyArray1::from_vec(py, v)
        .reshape(shape)?
        .into_any()
        .unbind())
}

fn i64_image<'py>(py: Python<'py>, v: Vec<i64>, shape: &[usize]) -> PyResult<Py<PyAny>> {
    Ok(PyArray1::from_vec(py, v)
        .reshape(shape)?
        .into_any()
        .unbind())
}

fn bool_image<'py>(py: Python<'py>, v: Vec<bool>, shape: &[usize]) -> PyResult<Py<PyAny>> {
    Ok(PyArray1::from_vec(py, v)
        .reshape(shape)?
        .into_any()
        .unbind())
}

fn vec3_py<'py>(py: Python<'py>, v: &Vector3<f64>) -> Bound<'py, PyAny> {
    PyArray1::from_slice(py, v.as_slice()).into_any()
}

/// An OpenCV pinhole camera: K (3, 3) pixels, size (width, height), pose world_from_camera
/// (4, 4) metres; x right, y down, z forward; pixel (row i, col j) centred at (u, v) = (j, i).
#[pyclass(name = "Camera", module = "medic", frozen)]
#[derive(Clone)]
pub struct PyCamera {
    pub inner: Camera,
}

#[pymethods]
impl PyCamera {
    #[new]
    #[allow(non_snake_case)]
    fn new(
        K: &Bound<'_, PyAny>,
        width: usize,
        height: usize,
        world_from_camera: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let k = matrix3(K, "K")?;
        let pose = matrix4(world_from_camera, "world_from_camera")?;
        let inner = Camera::new(k, width, height, pose).map_err(crate::error::to_py)?;
        Ok(Self { inner })
    }

    /// A camera at `eye` looking at `target` (world frame, m); `up` appears upwards (camera -y).
    #[staticmethod]
    #[allow(non_snake_case)]
    fn look_at(
        eye: &Bound<'_, PyAny>,
        target: &Bound<'_, PyAny>,
        up: &Bound<'_, PyAny>,
        K: &Bound<'_, PyAny>,
        width: usize,
        height: usize,
    ) -> PyResult<Self> {
        let eye = vector3(eye, "eye")?;
        let target = vector3(target, "target")?;
        let up = vector3(up, "up")?;
        let k = matrix3(K, "K")?;
        let inner =
            Camera::look_at(eye, target, up, k, width, height).map_err(crate::error::to_py)?;
        Ok(Self { inner })
    }

    /// Intrinsics (3, 3), pixels.
    #[getter]
    #[allow(non_snake_case)]
    fn K<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let k = self.inner.intrinsics().transpose();
        Ok(PyArray1::from_slice(py, k.as_slice())
            .reshape([3, 3])?
            .into_any())
    }

    /// Image width (pixels).
    #[getter]
    fn width(&self) -> usize {
        self.inner.width()
    }

    /// Image height (pixels).
    #[getter]
    fn height(&self) -> usize {
        self.inner.height()
    }

    /// (width, height) in pixels.
    #[getter]
    fn size(&self) -> (usize, usize) {
        (self.inner.width(), self.inner.height())
    }

    /// world_from_camera (4, 4), metres.
    #[getter]
    fn world_from_camera<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let m = self.inner.world_from_camera().transpose();
        Ok(PyArray1::from_slice(py, m.as_slice())
            .reshape([4, 4])?
            .into_any())
    }

    /// Camera centre (3,), metres, world frame.
    #[getter]
    fn centre<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        vec3_py(py, self.inner.centre())
    }

    /// Image points (P, 2) (u, v) in pixels of world points (P, 3) (m); NaN for points not in
    /// front of the camera. A single point (3,) gives (2,). A point in front whose image point
    /// overflows (coordinates near the float range) raises `GeometryError`.
    fn project<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (v, shape) = real_array(points, "points")?;
        let single = shape == [3];
        if !(single || (shape.len() == 2 && shape[1] == 3)) {
            return Err(shape_error("points", "(P, 3) or (3,)", &shape));
        }
        finite(&v, "points")?;
        let cam = &self.inner;
        let projected: Vec<Option<[f64; 2]>> = py.detach(|| {
            v.chunks_exact(3)
                .map(|p| {
                    cam.project(&Vector3::new(p[0], p[1], p[2]))
                        .map(|q| [q.x, q.y])
                })
                .collect()
        });
        let overflow = projected
            .iter()
            .position(|q| q.is_some_and(|q| !q.iter().all(|c| c.is_finite())));
        if let Some(i) = overflow {
            return Err(GEOMETRY_ERROR.err(format!(
                "point {i} projects outside the float range (its image point overflows)"
            )));
        }
        let uv: Vec<f64> = projected
            .into_iter()
            .flat_map(|q| q.unwrap_or([f64::NAN; 2]))
            .collect();
        let n = uv.len() / 2;
        let array = PyArray1::from_vec(py, uv);
        Ok(if single {
            array.into_any()
        } else {
            array.reshape([n, 2])?.into_any()
        })
    }

    /// Rays through image points (P, 2) (u, v) in pixels: (origins (P, 3), unit directions
    /// (P, 3)), world frame, metres.
    fn rays<'py>(
        &self,
        py: Python<'py>,
        pixels: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let uv = rows::<2>(pixels, "pixels")?;
        finite(uv.as_flattened(), "pixels")?;
        let cam = &self.inner;
        let (origins, directions): (Vec<[f64; 3]>, Vec<[f64; 3]>) = py.detach(|| {
            uv.iter()
                .map(|&[u, v]| {
                    let o = cam.centre();
                    let d = cam.unit_direction(u, v);
                    ([o.x, o.y, o.z], [d.x, d.y, d.z])
                })
                .unzip()
        });
        let n = uv.len();
        let o = PyArray1::from_slice(py, origins.as_flattened()).reshape([n, 3])?;
        let d = PyArray1::from_slice(py, directions.as_flattened()).reshape([n, 3])?;
        Ok((o.into_any(), d.into_any()))
    }

    /// The right eye of a rectified stereo pair whose left eye is this camera: centre moved by
    /// `baseline` metres along this camera's +x, same K, size and orientation.
    fn stereo_right(&self, baseline: f64) -> PyResult<Self> {
        let inner = self
            .inner
            .stereo_right(baseline)
            .map_err(crate::error::to_py)?;
        Ok(Self { inner })
    }

    fn __repr__(&self) -> String {
        let c = self.inner.centre();
        let k = self.inner.intrinsics();
        format!(
            "Camera(width={}, height={}, fx={}, fy={}, centre=[{:.4}, {:.4}, {:.4}])",
            self.inner.width(),
            self.inner.height(),
            k[(0, 0)],
            k[(1, 1)],
            c.x,
            c.y,
            c.z
        )
    }
}

/// First hits per pixel: depth (H, W) m (inf on miss), face (H, W) int64 (-1 on miss),
/// barycentric (H, W, 3) and normal (H, W, 3) (NaN on miss). With stride s the images are
/// (ceil(H/s), ceil(W/s)) and element (a, b) is pixel (a*s, b*s).
#[pyclass(name = "RenderResult", module = "medic", frozen)]
pub struct PyRenderResult {
    depth: Py<PyAny>,
    face: Py<PyAny>,
    barycentric: Py<PyAny>,
    normal: Py<PyAny>,
    stride: usize,
    hits: usize,
}

impl PyRenderResult {
    fn from_core(py: Python<'_>, r: RenderResult) -> PyResult<Self> {
        let (rows, cols) = (r.grid.rows, r.grid.cols);
        let hits = r.hit_count();
        Ok(Self {
            depth: f64_image(py, r.depth, &[rows, cols])?,
            face: i64_image(py, r.face, &[rows, cols])?,
            barycentric: f64_image(py, r.barycentric.into_flattened(), &[rows, cols, 3])?,
            normal: f64_image(py, r.normal.into_flattened(), &[rows, cols, 3])?,
            stride: r.grid.stride,
            hits,
        })
    }
}

#[pymethods]
impl PyRenderResult {
    /// Camera-frame depth (m), inf where the ray misses.
    #[getter]
    fn depth(&self, py: Python<'_>) -> Py<PyAny> {
        self.depth.clone_ref(py)
    }

    /// Surface face id (index into mesh.surface_faces), -1 where the ray misses.
    #[getter]
    fn face(&self, py: Python<'_>) -> Py<PyAny> {
        self.face.clone_ref(py)
    }

    /// Barycentric weights of the face's vertices, NaN where the ray misses.
    #[getter]
    fn barycentric(&self, py: Python<'_>) -> Py<PyAny> {
        self.barycentric.clone_ref(py)
    }

    /// Outward unit normal of the hit face (world frame), NaN where the ray misses.
    #[getter]
    fn normal(&self, py: Python<'_>) -> Py<PyAny> {
        self.normal.clone_ref(py)
    }

    /// Pixel stride of the images.
    #[getter]
    fn stride(&self) -> usize {
        self.stride
    }

    /// Number of pixels that hit the surface.
    #[getter]
    fn hit_count(&self) -> usize {
        self.hits
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let shape: Vec<usize> = self.depth.bind(py).getattr("shape")?.extract()?;
        Ok(format!(
            "RenderResult(shape={shape:?}, stride={}, hit_count={})",
            self.stride, self.hits
        ))
    }
}

/// BVH over the deformed surface of a mesh (parry3d): `update(x)` as the tissue moves, then
/// `render`, `visible_faces` (M^vis) and `pick`.
#[pyclass(name = "RaycastScene", module = "medic")]
pub struct PyRaycastScene {
    inner: RaycastScene,
    mesh: Py<PyTetMesh>,
}

fn mask_values(obj: &Bound<'_, PyAny>, camera: &Camera) -> PyResult<Vec<bool>> {
    let np = obj.py().import("numpy")?;
    let array = np
        .call_method1("asarray", (obj, "bool"))
        .and_then(|a| np.call_method1("ascontiguousarray", (a,)))
        .map_err(|e| GEOMETRY_ERROR.err(format!("mask is not a boolean array: {e}")))?;
    let array = array.cast_into::<PyArrayDyn<bool>>()?.readonly();
    let (w, h) = (camera.width(), camera.height());
    if array.shape() != [h, w] {
        return Err(GEOMETRY_ERROR.err(format!(
            "mask must have the camera's image shape (height, width) = ({h}, {w}), got {:?}",
            array.shape()
        )));
    }
    Ok(array.as_slice()?.to_vec())
}

fn pick_py<'py>(
    py: Python<'py>,
    scene: &RaycastScene,
    camera: &Camera,
    pixel: &Bound<'py, PyAny>,
) -> PyResult<Option<Bound<'py, PyTuple>>> {
    let (uv, shape) = real_array(pixel, "pixel")?;
    if shape != [2] {
        return Err(shape_error("pixel", "(2,) = (u, v)", &shape));
    }
    let pick = detached(py, || scene.pick(camera, uv[0], uv[1]))?;
    pick.map(|p| {
        PyTuple::new(
            py,
            [
                p.face.into_pyobject(py)?.into_any(),
                PyArray1::from_slice(py, &p.barycentric).into_any(),
                vec3_py(py, &p.point),
            ],
        )
    })
    .transpose()
}

#[pymethods]
impl PyRaycastScene {
    #[new]
    #[pyo3(signature = (mesh, x = None, *, rebuild_ratio = DEFAULT_REBUILD_RATIO))]
    fn new(
        py: Python<'_>,
        mesh: Py<PyTetMesh>,
        x: Option<&Bound<'_, PyAny>>,
        rebuild_ratio: f64,
    ) -> PyResult<Self> {
        let core_mesh = mesh.get().inner.clone();
        let x = x.map(state).transpose()?;
        let inner = detached(py, || {
            let mut scene = match &x {
                Some(x) => RaycastScene::with_state(&core_mesh, x)?,
                None => RaycastScene::new(&core_mesh),
            };
            scene.set_rebuild_ratio(rebuild_ratio)?;
            Ok::<_, medic_core::raycast::RaycastError>(scene)
        })?;
        Ok(Self { inner, mesh })
    }

    /// The mesh.
    #[getter]
    fn mesh(&self, py: Python<'_>) -> Py<PyTetMesh> {
        self.mesh.clone_ref(py)
    }

    /// Number of surface faces (the length of visible_faces' result).
    #[getter]
    fn n_faces(&self) -> usize {
        self.inner.n_faces()
    }

    /// Current positions (N, 3), metres.
    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        crate::arrays::points_to_py(py, self.inner.positions())
    }

    /// Rebuild threshold: update() rebuilds when the refitted tree's cost exceeds this multiple
    /// of its cost when built.
    #[getter]
    fn rebuild_ratio(&self) -> f64 {
        self.inner.rebuild_ratio()
    }

    /// "refit" or "rebuild": what the last update (or construction) did.
    #[getter]
    fn last_update(&self) -> &'static str {
        self.inner.last_update().name()
    }

    /// Full BVH builds so far (construction included).
    #[getter]
    fn rebuild_count(&self) -> usize {
        self.inner.rebuild_count()
    }

    /// BVH refits so far.
    #[getter]
    fn refit_count(&self) -> usize {
        self.inner.refit_count()
    }

    /// Moves the surface to state x (N, 3) m; returns "refit" or "rebuild".
    fn update(&mut self, py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<&'static str> {
        let x = state(x)?;
        let scene = &mut self.inner;
        Ok(detached(py, || scene.update(&x))?.name())
    }

    /// Rebuilds the BVH from scratch at the current state.
    fn rebuild(&mut self, py: Python<'_>) {
        let scene = &mut self.inner;
        py.detach(|| scene.rebuild());
    }

    /// First hits through the camera's pixels at `stride`.
    #[pyo3(signature = (camera, *, stride = 1))]
    fn render(&self, py: Python<'_>, camera: &PyCamera, stride: usize) -> PyResult<PyRenderResult> {
        let (scene, cam) = (&self.inner, &camera.inner);
        let result = detached(py, || scene.render(cam, stride))?;
        PyRenderResult::from_core(py, result)
    }

    /// M^vis: bool (F,), faces hit first by a ray through a sampled pixel (stride) set in `mask`
    /// ((H, W) bool, default all).
    #[pyo3(signature = (camera, *, mask = None, stride = 4))]
    fn visible_faces<'py>(
        &self,
        py: Python<'py>,
        camera: &PyCamera,
        mask: Option<&Bound<'py, PyAny>>,
        stride: usize,
    ) -> PyResult<Bound<'py, PyAny>> {
        let mask = mask.map(|m| mask_values(m, &camera.inner)).transpose()?;
        let (scene, cam) = (&self.inner, &camera.inner);
        let visible = detached(py, || scene.visible_faces(cam, mask.as_deref(), stride))?;
        Ok(PyArray1::from_vec(py, visible).into_any())
    }

    /// (face, barycentric (3,), point (3,) m) seen through image point pixel = (u, v), or None.
    fn pick<'py>(
        &self,
        py: Python<'py>,
        camera: &PyCamera,
        pixel: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyTuple>>> {
        pick_py(py, &self.inner, &camera.inner, pixel)
    }

    fn __repr__(&self) -> String {
        format!(
            "RaycastScene(n_faces={}, last_update={:?}, rebuilds={}, refits={})",
            self.inner.n_faces(),
            self.inner.last_update().name(),
            self.inner.rebuild_count(),
            self.inner.refit_count()
        )
    }
}

/// One-shot render of `mesh` at state `x` (default rest) through `camera`.
#[pyfunction]
#[pyo3(signature = (mesh, x, camera, stride = 1))]
fn raycast(
    py: Python<'_>,
    mesh: &PyTetMesh,
    x: Option<&Bound<'_, PyAny>>,
    camera: &PyCamera,
    stride: usize,
) -> PyResult<PyRenderResult> {
    let x = x.map(state).transpose()?;
    let (core_mesh, cam) = (mesh.inner.clone(), &camera.inner);
    let result = detached(py, || {
        let scene = match &x {
            Some(x) => RaycastScene::with_state(&core_mesh, x)?,
            None => RaycastScene::new(&core_mesh),
        };
        scene.render(cam, stride)
    })?;
    PyRenderResult::from_core(py, result)
}

/// One-shot M^vis of `mesh` at state `x` (default rest) through `camera`.
#[pyfunction]
#[pyo3(signature = (mesh, x, camera, mask = None, stride = 4))]
fn visible_faces<'py>(
    py: Python<'py>,
    mesh: &PyTetMesh,
    x: Option<&Bound<'py, PyAny>>,
    camera: &PyCamera,
    mask: Option<&Bound<'py, PyAny>>,
    stride: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let x = x.map(state).transpose()?;
    let mask = mask.map(|m| mask_values(m, &camera.inner)).transpose()?;
    let (core_mesh, cam) = (mesh.inner.clone(), &camera.inner);
    let visible = detached(py, || {
        let scene = match &x {
            Some(x) => RaycastScene::with_state(&core_mesh, x)?,
            None => RaycastScene::new(&core_mesh),
        };
        scene.visible_faces(cam, mask.as_deref(), stride)
    })?;
    Ok(PyArray1::from_vec(py, visible).into_any())
}

/// A capped cylinder occluder (the tool shaft) around the segment start-end (m, world frame).
#[pyclass(name = "Cylinder", module = "medic", frozen)]
#[derive(Clone)]
pub struct PyCylinder {
    inner: Cylinder,
}

#[pymethods]
impl PyCylinder {
    #[new]
    fn new(start: &Bound<'_, PyAny>, end: &Bound<'_, PyAny>, radius: f64) -> PyResult<Self> {
        let start = vector3(start, "start")?;
        let end = vector3(end, "end")?;
        let inner = Cylinder::new(start, end, radius).map_err(crate::error::to_py)?;
        Ok(Self { inner })
    }

    /// Axis start (3,), m.
    #[getter]
    fn start<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        vec3_py(py, self.inner.start())
    }

    /// Axis end (3,), m.
    #[getter]
    fn end<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        vec3_py(py, self.inner.end())
    }

    /// Radius (m).
    #[getter]
    fn radius(&self) -> f64 {
        self.inner.radius()
    }

    fn __repr__(&self) -> String {
        let (s, e) = (self.inner.start(), self.inner.end());
        format!(
            "Cylinder(start=[{:.4}, {:.4}, {:.4}], end=[{:.4}, {:.4}, {:.4}], radius={})",
            s.x,
            s.y,
            s.z,
            e.x,
            e.y,
            e.z,
            self.inner.radius()
        )
    }
}

/// A rendered stereo pair with its ground truth (all (H, W) row-major, left eye unless
/// suffixed `_right`).
#[pyclass(name = "StereoFrame", module = "medic", frozen)]
pub struct PyStereoFrame {
    left: Py<PyAny>,
    right: Py<PyAny>,
    depth: Py<PyAny>,
    depth_right: Py<PyAny>,
    face: Py<PyAny>,
    face_right: Py<PyAny>,
    tool_mask: Py<PyAny>,
    tool_mask_right: Py<PyAny>,
    marker_mask: Py<PyAny>,
    marker_mask_right: Py<PyAny>,
    light: Py<PyAny>,
}

/// The arrays of one eye: (rgb, depth, face, tool, marker).
type EyeArrays = (Py<PyAny>, Py<PyAny>, Py<PyAny>, Py<PyAny>, Py<PyAny>);

fn eye_arrays(py: Python<'_>, eye: EyeImage) -> PyResult<EyeArrays> {
    let shape = [eye.height, eye.width];
    let rgb = PyArray1::from_vec(py, eye.rgb)
        .reshape([eye.height, eye.width, 3])?
        .into_any()
        .unbind();
    Ok((
        rgb,
        f64_image(py, eye.depth, &shape)?,
        i64_image(py, eye.face, &shape)?,
        bool_image(py, eye.tool, &shape)?,
        bool_image(py, eye.marker, &shape)?,
    ))
}

impl PyStereoFrame {
    fn from_core(py: Python<'_>, frame: StereoFrame) -> PyResult<Self> {
        let light = vec3_py(py, &frame.light).unbind();
        let (left, depth, face, tool_mask, marker_mask) = eye_arrays(py, frame.left)?;
        let (right, depth_right, face_right, tool_mask_right, marker_mask_right) =
            eye_arrays(py, frame.right)?;
        Ok(Self {
            left,
            right,
            depth,
            depth_right,
            face,
            face_right,
            tool_mask,
            tool_mask_right,
            marker_mask,
            marker_mask_right,
            light,
        })
    }
}

#[pymethods]
impl PyStereoFrame {
    /// Left image (H, W, 3) uint8 RGB.
    #[getter]
    fn left(&self, py: Python<'_>) -> Py<PyAny> {
        self.left.clone_ref(py)
    }

    /// Right image (H, W, 3) uint8 RGB.
    #[getter]
    fn right(&self, py: Python<'_>) -> Py<PyAny> {
        self.right.clone_ref(py)
    }

    /// Ground-truth depth of the left eye (H, W) m: camera-frame z of tissue or tool, inf for
    /// the background.
    #[getter]
    fn depth(&self, py: Python<'_>) -> Py<PyAny> {
        self.depth.clone_ref(py)
    }

    /// Ground-truth depth of the right eye (H, W) m.
    #[getter]
    fn depth_right(&self, py: Python<'_>) -> Py<PyAny> {
        self.depth_right.clone_ref(py)
    }

    /// Tissue face seen by each left pixel (H, W) int64, -1 for tool or background.
    #[getter]
    fn face(&self, py: Python<'_>) -> Py<PyAny> {
        self.face.clone_ref(py)
    }

    /// Tissue face seen by each right pixel (H, W) int64.
    #[getter]
    fn face_right(&self, py: Python<'_>) -> Py<PyAny> {
        self.face_right.clone_ref(py)
    }

    /// Left pixels that see a tool (H, W) bool.
    #[getter]
    fn tool_mask(&self, py: Python<'_>) -> Py<PyAny> {
        self.tool_mask.clone_ref(py)
    }

    /// Right pixels that see a tool (H, W) bool.
    #[getter]
    fn tool_mask_right(&self, py: Python<'_>) -> Py<PyAny> {
        self.tool_mask_right.clone_ref(py)
    }

    /// Left pixels that see marker paint (H, W) bool.
    #[getter]
    fn marker_mask(&self, py: Python<'_>) -> Py<PyAny> {
        self.marker_mask.clone_ref(py)
    }

    /// Right pixels that see marker paint (H, W) bool.
    #[getter]
    fn marker_mask_right(&self, py: Python<'_>) -> Py<PyAny> {
        self.marker_mask_right.clone_ref(py)
    }

    /// Light position (3,) m, world frame (midway between the camera centres).
    #[getter]
    fn light(&self, py: Python<'_>) -> Py<PyAny> {
        self.light.clone_ref(py)
    }
}

/// The simulated stereo endoscope: speckled tissue texture and a blue marker band in material
/// (rest) coordinates, a Lambertian point light at the endoscope tip, seeded sensor noise, tool
/// cylinders occluding the tissue.
#[pyclass(name = "StereoRenderer", module = "medic", frozen)]
pub struct PyStereoRenderer {
    inner: StereoRenderer,
}

#[pymethods]
impl PyStereoRenderer {
    #[new]
    #[pyo3(signature = (
        *,
        tissue_color = None,
        speckle_size = SurfaceTexture::default().speckle_size,
        speckle_contrast = SurfaceTexture::default().speckle_contrast,
        texture_seed = 0,
        marker = None,
        marker_half_width = 0.003,
        marker_color = None,
        ambient = Shading::default().ambient,
        diffuse = Shading::default().diffuse,
        reference_distance = Shading::default().reference_distance,
        background = None,
        tool_color = None,
        noise_sigma = SensorNoise::default().sigma,
        seed = 0,
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        tissue_color: Option<&Bound<'_, PyAny>>,
        speckle_size: f64,
        speckle_contrast: f64,
        texture_seed: u64,
        marker: Option<&Bound<'_, PyAny>>,
        marker_half_width: f64,
        marker_color: Option<&Bound<'_, PyAny>>,
        ambient: f64,
        diffuse: f64,
        reference_distance: f64,
        background: Option<&Bound<'_, PyAny>>,
        tool_color: Option<&Bound<'_, PyAny>>,
        noise_sigma: f64,
        seed: u64,
    ) -> PyResult<Self> {
        let defaults = Shading::default();
        let marker = marker
            .map(|m| -> PyResult<MarkerBand> {
                let (v, shape) = real_array(m, "marker")?;
                if shape != [2, 3] {
                    return Err(shape_error("marker", "(2, 3) = (start, end)", &shape));
                }
                finite(&v, "marker")?;
                Ok(MarkerBand {
                    start: Vector3::new(v[0], v[1], v[2]),
                    end: Vector3::new(v[3], v[4], v[5]),
                    half_width: marker_half_width,
                    color: marker_color
                        .map(|c| color(c, "marker_color"))
                        .transpose()?
                        .unwrap_or([0.10, 0.25, 0.85]),
                })
            })
            .transpose()?;
        let texture = SurfaceTexture {
            base_color: tissue_color
                .map(|c| color(c, "tissue_color"))
                .transpose()?
                .unwrap_or(SurfaceTexture::default().base_color),
            speckle_size,
            speckle_contrast,
            seed: texture_seed,
            marker,
        };
        let shading = Shading {
            ambient,
            diffuse,
            reference_distance,
            background: background
                .map(|c| color(c, "background"))
                .transpose()?
                .unwrap_or(defaults.background),
            tool_color: tool_color
                .map(|c| color(c, "tool_color"))
                .transpose()?
                .unwrap_or(defaults.tool_color),
        };
        let noise = SensorNoise {
            sigma: noise_sigma,
            seed,
        };
        let inner = StereoRenderer::new(texture, shading, noise).map_err(crate::error::to_py)?;
        Ok(Self { inner })
    }

    /// Renders `scene` through `left` and `right` with `tools` (Cylinders) in front; `frame`
    /// numbers the exposure for the sensor noise.
    #[pyo3(signature = (scene, left, right, *, tools = Vec::new(), frame = 0))]
    fn render(
        &self,
        py: Python<'_>,
        scene: PyRef<'_, PyRaycastScene>,
        left: &PyCamera,
        right: &PyCamera,
        tools: Vec<PyRef<'_, PyCylinder>>,
        frame: u64,
    ) -> PyResult<PyStereoFrame> {
        let tools: Vec<Cylinder> = tools.iter().map(|t| t.inner).collect();
        let (renderer, scene, l, r) = (&self.inner, &scene.inner, &left.inner, &right.inner);
        let frame = detached(py, || {
            Ok::<_, medic_core::raycast::RaycastError>(renderer.render(scene, l, r, &tools, frame))
        })?;
        PyStereoFrame::from_core(py, frame)
    }

    /// Whether a marker band is painted.
    #[getter]
    fn has_marker(&self) -> bool {
        self.inner.texture().marker.is_some()
    }

    /// Standard deviation of the sensor noise (8-bit grey levels).
    #[getter]
    fn noise_sigma(&self) -> f64 {
        self.inner.noise().sigma
    }

    /// Seed of the sensor noise.
    #[getter]
    fn seed(&self) -> u64 {
        self.inner.noise().seed
    }
}

/// Adds the classes and functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyCamera>()?;
    m.add_class::<PyRaycastScene>()?;
    m.add_class::<PyRenderResult>()?;
    m.add_class::<PyCylinder>()?;
    m.add_class::<PyStereoRenderer>()?;
    m.add_class::<PyStereoFrame>()?;
    m.add_function(wrap_pyfunction!(raycast, m)?)?;
    m.add_function(wrap_pyfunction!(visible_faces, m)?)?;
    Ok(())
}

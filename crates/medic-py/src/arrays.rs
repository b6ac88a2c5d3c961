//! NumPy ↔ core conversions with clear errors: shape, dtype and finiteness are checked here
//! so the core only ever sees well-formed data.
use nalgebra::Vector3;
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::exceptions::{ExceptionClass, GEOMETRY_ERROR, MESH_ERROR, PARAMETER_ERROR};

/// Which exception a malformed argument raises.
#[derive(Clone, Copy)]
pub enum Arg {
    /// Mesh data: `MeshError`.
    Mesh,
    /// Anything else: `ParameterError`.
    Parameter,
    /// Cameras, poses and other geometry: `GeometryError`.
    Geometry,
}

impl Arg {
    fn class(self) -> &'static ExceptionClass {
        match self {
            Arg::Mesh => &MESH_ERROR,
            Arg::Parameter => &PARAMETER_ERROR,
            Arg::Geometry => &GEOMETRY_ERROR,
        }
    }

    pub(crate) fn err(self, message: String) -> PyErr {
        self.class().err(message)
    }
}

/// A checked array: values as a flat row-major vector plus the shape.
struct Checked<T> {
    values: Vec<T>,
    shape: Vec<usize>,
}

fn checked<T: numpy::Element + Copy>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    arg: Arg,
    kinds: &str,
    dtype: &str,
) -> PyResult<Checked<T>> {
    let np = obj.py().import("numpy")?;
    let array = np
        .call_method1("asarray", (obj,))
        .map_err(|e| arg.err(format!("{name} is not an array: {e}")))?;
    let kind: String = array.getattr("dtype")?.getattr("kind")?.extract()?;
    if !kinds.contains(kind.as_str()) {
        let found: String = array.getattr("dtype")?.str()?.extract()?;
        let wanted = match kinds {
            "b" => "booleans (a mask)",
            k if k.contains('f') => "real numbers",
            _ => "integers",
        };
        return Err(arg.err(format!("{name} must hold {wanted}, got dtype {found}")));
    }
    let array = np.call_method1("ascontiguousarray", (array, dtype))?;
    let array: PyReadonlyArrayDyn<'_, T> = array.cast_into::<PyArrayDyn<T>>()?.readonly();
    Ok(Checked {
        values: array.as_slice()?.to_vec(),
        shape: array.shape().to_vec(),
    })
}

fn check_shape(shape: &[usize], expected: &[Option<usize>], name: &str, arg: Arg) -> PyResult<()> {
    let fits = shape.len() == expected.len()
        && shape
            .iter()
            .zip(expected)
            .all(|(s, e)| e.is_none_or(|e| *s == e));
    if fits {
        return Ok(());
    }
    let want: Vec<String> = expected
        .iter()
        .map(|e| e.map_or("N".to_string(), |e| e.to_string()))
        .collect();
    Err(arg.err(format!(
        "{name} must have shape ({}), got {shape:?}",
        want.join(", ")
    )))
}

/// Real values of any shape (integers and floats; not booleans, complex or text), possibly
/// non-finite, with the shape.
pub fn raw_reals(obj: &Bound<'_, PyAny>, name: &str, arg: Arg) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let a = checked::<f64>(obj, name, arg, "fiu", "float64")?;
    Ok((a.values, a.shape))
}

/// Real values of any shape, all finite, with the shape.
pub fn reals(obj: &Bound<'_, PyAny>, name: &str, arg: Arg) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let (values, shape) = raw_reals(obj, name, arg)?;
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(arg.err(format!("{name} has a non-finite value at flat index {i}")));
    }
    Ok((values, shape))
}

/// An (N, 3) array of points (m), possibly with NaN/inf (for data the core filters itself,
/// such as point clouds).
pub fn raw_points(obj: &Bound<'_, PyAny>, name: &str, arg: Arg) -> PyResult<Vec<Vector3<f64>>> {
    let a = checked::<f64>(obj, name, arg, "fiu", "float64")?;
    check_shape(&a.shape, &[None, Some(3)], name, arg)?;
    Ok(a.values
        .chunks_exact(3)
        .map(|c| Vector3::new(c[0], c[1], c[2]))
        .collect())
}

/// An (N, 3) array of finite points (m).
pub fn points(obj: &Bound<'_, PyAny>, name: &str, arg: Arg) -> PyResult<Vec<Vector3<f64>>> {
    let points = raw_points(obj, name, arg)?;
    if let Some(row) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(arg.err(format!("{name} row {row} has a non-finite coordinate")));
    }
    Ok(points)
}

/// A (F,) boolean mask, one entry per surface face; other dtypes (face indices, 0/1
/// integers) are rejected.
pub fn face_mask(obj: &Bound<'_, PyAny>, name: &str, arg: Arg) -> PyResult<Vec<bool>> {
    let a = checked::<bool>(obj, name, arg, "b", "bool")?;
    check_shape(&a.shape, &[None], name, arg)?;
    Ok(a.values)
}

/// A (3,) finite point (m).
pub fn point(obj: &Bound<'_, PyAny>, name: &str, arg: Arg) -> PyResult<Vector3<f64>> {
    let (values, shape) = reals(obj, name, arg)?;
    check_shape(&shape, &[Some(3)], name, arg)?;
    Ok(Vector3::new(values[0], values[1], values[2]))
}

/// An (M, K) integer array, one row per element.
pub fn index_rows<const K: usize>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    arg: Arg,
) -> PyResult<Vec<[i64; K]>> {
    let a = checked::<i64>(obj, name, arg, "iu", "int64")?;
    check_shape(&a.shape, &[None, Some(K)], name, arg)?;
    Ok(a.values
        .chunks_exact(K)
        .map(|c| std::array::from_fn(|i| c[i]))
        .collect())
}

/// A 1-D array of non-negative indices.
pub fn indices(obj: &Bound<'_, PyAny>, name: &str, arg: Arg) -> PyResult<Vec<usize>> {
    let a = checked::<i64>(obj, name, arg, "iu", "int64")?;
    check_shape(&a.shape, &[None], name, arg)?;
    a.values
        .iter()
        .map(|&i| {
            usize::try_from(i).map_err(|_| arg.err(format!("{name} has a negative index {i}")))
        })
        .collect()
}

/// (N, 3) float64 array from points.
pub fn points_to_py<'py>(py: Python<'py>, x: &[Vector3<f64>]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f64> = x.iter().flat_map(|v| [v.x, v.y, v.z]).collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([x.len(), 3])?
        .into_any())
}

/// (M, K) int64 array from index rows.
pub fn rows_to_py<'py, const K: usize>(
    py: Python<'py>,
    rows: &[[usize; K]],
) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<i64> = rows.iter().flatten().map(|&i| i as i64).collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([rows.len(), K])?
        .into_any())
}

/// 1-D int64 array from indices.
pub fn indices_to_py<'py>(py: Python<'py>, ids: &[usize]) -> Bound<'py, PyAny> {
    PyArray1::from_vec(py, ids.iter().map(|&i| i as i64).collect()).into_any()
}

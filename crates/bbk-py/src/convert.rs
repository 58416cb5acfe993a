//! numpy arrays in, checked Rust values out.
//!
//! Every array argument goes through one of these functions, which accept any array-like of real numbers
//! (numpy arrays of any float or integer dtype, in any memory layout, and nested lists), copy it into
//! `float64` C order, and check its shape and values. A problem is a `TypeError` (not numbers: strings,
//! booleans, complex, objects) or a `ValueError` (wrong number of dimensions or length, empty,
//! non-finite), and its message starts with the argument's name.

use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

/// `obj` as a C-contiguous numpy array of `dtype` (a copy unless it already is one), refused with a
/// `TypeError` unless its own dtype kind is one of `kinds` (numpy's `dtype.kind` letters).
fn numpy_array<'py>(
    name: &str,
    obj: &Bound<'py, PyAny>,
    (kinds, dtype, what): (&[&str], &str, &str),
) -> PyResult<Bound<'py, PyAny>> {
    let numpy = obj.py().import("numpy")?;
    let array = numpy.call_method1("asarray", (obj,)).map_err(|error| {
        PyTypeError::new_err(format!(
            "{name}: expected an array of {what}, got {} ({error})",
            type_name(obj)
        ))
    })?;
    let own = array.getattr("dtype")?;
    let kind: String = own.getattr("kind")?.extract()?;
    if !kinds.contains(&kind.as_str()) {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected an array of {what}, got dtype {}",
            own.str()?
        )));
    }
    numpy.call_method1("ascontiguousarray", (array, dtype))
}

/// `obj` as a C-contiguous float64 numpy array (a copy unless it already is one).
fn float_array<'py>(name: &str, obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let array = numpy_array(name, obj, (&["f", "i", "u"], "float64", "real numbers"))?;
    Ok(array.cast_into::<PyArrayDyn<f64>>()?)
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map_or_else(|_| "an object".to_owned(), |n| n.to_string())
}

fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

fn check_finite(name: &str, values: &[f64], columns: usize) -> PyResult<()> {
    if let Some(index) = values.iter().position(|v| !v.is_finite()) {
        let at = match index.checked_div(columns) {
            None => format!("{index}"),
            Some(row) => format!("({row}, {})", index % columns),
        };
        return Err(PyValueError::new_err(format!(
            "{name} has a non-finite value {} at index {at}",
            values[index]
        )));
    }
    Ok(())
}

/// The length of a 1-D, non-empty `shape`.
fn non_empty_1d(name: &str, shape: &[usize]) -> PyResult<usize> {
    match shape {
        [0] => Err(PyValueError::new_err(format!("{name} is empty"))),
        [n] => Ok(*n),
        _ => Err(PyValueError::new_err(format!(
            "{name}: expected a 1-D array, got shape {}",
            shape_text(shape)
        ))),
    }
}

/// A non-empty 1-D array of finite reals, of length `len` when given.
pub(crate) fn vector(name: &str, obj: &Bound<'_, PyAny>, len: Option<usize>) -> PyResult<Vec<f64>> {
    let array = float_array(name, obj)?;
    let shape = non_empty_1d(name, array.shape())?;
    if let Some(len) = len
        && shape != len
    {
        return Err(PyValueError::new_err(format!(
            "{name}: expected length {len}, got {shape}"
        )));
    }
    let values = array.readonly().as_slice()?.to_vec();
    check_finite(name, &values, 0)?;
    Ok(values)
}

/// A 2-D array of finite reals with at least one row, `columns` columns when given: (row-major values,
/// rows, columns).
pub(crate) fn matrix(
    name: &str,
    obj: &Bound<'_, PyAny>,
    columns: Option<usize>,
) -> PyResult<(Vec<f64>, usize, usize)> {
    let array = float_array(name, obj)?;
    let shape = array.shape().to_vec();
    if shape.len() != 2 {
        return Err(PyValueError::new_err(format!(
            "{name}: expected a 2-D array, got shape {}",
            shape_text(&shape)
        )));
    }
    if shape[0] == 0 || shape[1] == 0 {
        return Err(PyValueError::new_err(format!(
            "{name} is empty (shape {})",
            shape_text(&shape)
        )));
    }
    if let Some(columns) = columns
        && shape[1] != columns
    {
        return Err(PyValueError::new_err(format!(
            "{name}: expected {columns} columns, got shape {}",
            shape_text(&shape)
        )));
    }
    let values = array.readonly().as_slice()?.to_vec();
    check_finite(name, &values, shape[1])?;
    Ok((values, shape[0], shape[1]))
}

/// A non-empty 1-D array of non-negative integers (any integer dtype, or floats that are whole numbers
/// are refused: actions are indices).
pub(crate) fn indices(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<usize>> {
    let array = numpy_array(
        name,
        obj,
        (&["i", "u"], "int64", "integers (action indices)"),
    )?
    .cast_into::<PyArrayDyn<i64>>()?;
    non_empty_1d(name, array.shape())?;
    let values = array.readonly().as_slice()?.to_vec();
    values
        .iter()
        .enumerate()
        .map(|(index, &v)| {
            usize::try_from(v).map_err(|_| {
                PyValueError::new_err(format!("{name} has a negative value {v} at index {index}"))
            })
        })
        .collect()
}

/// A finite real scalar.
pub(crate) fn finite(name: &str, value: f64) -> PyResult<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(PyValueError::new_err(format!(
            "{name} must be finite, got {value}"
        )))
    }
}

/// A box `[(lo, hi), ...]` (any 2-column array-like) with finite lo < hi in every row.
pub(crate) fn bounds(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<(f64, f64)>> {
    let (values, rows, _) = matrix(name, obj, Some(2))?;
    (0..rows)
        .map(|i| {
            let (lo, hi) = (values[2 * i], values[2 * i + 1]);
            if lo < hi {
                Ok((lo, hi))
            } else {
                Err(PyValueError::new_err(format!(
                    "{name}: row {i} has lo = {lo} ≥ hi = {hi}; every bound needs lo < hi"
                )))
            }
        })
        .collect()
}

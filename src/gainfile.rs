//! Gain files: a TOML or JSON document with the gain `F` (rows of numbers; one flat list is one
//! row), as written by `riplmi synth --json` (whose other keys are ignored).
#![allow(non_snake_case)]

use nalgebra::DMatrix;

use crate::error::{Error, Result};

/// Format of a gain file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// `F = [[...], ...]`.
    Toml,
    /// `{"F": [[...], ...], ...}`.
    Json,
}

impl Format {
    /// The format a path's extension names (`.json`, else TOML).
    pub fn of_path(path: &str) -> Format {
        if path.to_ascii_lowercase().ends_with(".json") {
            Format::Json
        } else {
            Format::Toml
        }
    }
}

/// A number of a gain, from TOML or JSON.
fn number(path: &str, v: Option<f64>, at: &str) -> Result<f64> {
    match v {
        Some(x) if x.is_finite() => Ok(x),
        Some(_) => Err(Error::NonFinite { field: format!("{path}: F{at}") }),
        None => Err(Error::invalid(format!("{path}: F{at}"), "not a number")),
    }
}

/// Rows of numbers (`Vec` of rows), checked rectangular, non-empty and within the limits.
fn to_matrix(path: &str, rows: Vec<Vec<f64>>) -> Result<DMatrix<f64>> {
    let field = format!("{path}: F");
    if rows.is_empty() || rows[0].is_empty() {
        return Err(Error::invalid(field, "is empty"));
    }
    let c = rows[0].len();
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != c) {
        return Err(Error::Dimension { field, expected: format!("every row of length {c}"), got: format!("row {} of length {}", i + 1, r.len()) });
    }
    crate::limits::require(&field, rows.len() as f64, "MAX_INPUTS", crate::limits::MAX_INPUTS, "rows:")?;
    crate::limits::require(&field, c as f64, "MAX_STATES", crate::limits::MAX_STATES, "columns:")?;
    let data: Vec<f64> = rows.iter().flatten().copied().collect();
    Ok(DMatrix::from_row_slice(rows.len(), c, &data))
}

/// The gain `F` of a gain file's text; `path` names the file in errors.
pub fn parse_gain(text: &str, path: &str, format: Format) -> Result<DMatrix<f64>> {
    crate::limits::require(path, text.len() as f64, "MAX_FILE_BYTES", crate::limits::MAX_FILE_BYTES, "a file of bytes:")?;
    let one_line = |e: String| e.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join(" ");
    let rows: Vec<Vec<f64>> = match format {
        Format::Json => {
            let v: serde_json::Value = serde_json::from_str(text)
                .map_err(|e| Error::Parse { path: path.into(), message: format!("not valid JSON: {}", one_line(e.to_string())) })?;
            let F = match v.as_object().and_then(|o| o.get("F")) {
                None => return Err(Error::invalid(format!("{path}: F"), "missing: no gain 'F' in the file")),
                Some(serde_json::Value::Null) => return Err(Error::invalid(format!("{path}: F"), "is null (the synthesis gave no gain)")),
                Some(F) => F,
            };
            let arr = F.as_array().ok_or_else(|| Error::invalid(format!("{path}: F"), "must be a list of rows of numbers"))?;
            if arr.iter().all(|x| !x.is_array()) {
                vec![arr.iter().enumerate().map(|(j, x)| number(path, x.as_f64(), &format!("[{j}]"))).collect::<Result<_>>()?]
            } else {
                arr.iter()
                    .enumerate()
                    .map(|(i, r)| {
                        let r = r.as_array().ok_or_else(|| Error::invalid(format!("{path}: F[{i}]"), "must be a row (a list of numbers)"))?;
                        r.iter().enumerate().map(|(j, x)| number(path, x.as_f64(), &format!("[{i}][{j}]"))).collect()
                    })
                    .collect::<Result<_>>()?
            }
        }
        Format::Toml => {
            let v: toml::Table = toml::from_str(text)
                .map_err(|e| Error::Parse { path: path.into(), message: format!("not valid TOML: {}", one_line(e.to_string())) })?;
            let F = v.get("F").ok_or_else(|| Error::invalid(format!("{path}: F"), "missing: no gain 'F' in the file"))?;
            let num = |x: &toml::Value| match x {
                toml::Value::Float(f) => Some(*f),
                toml::Value::Integer(i) => Some(*i as f64),
                _ => None,
            };
            let arr = F.as_array().ok_or_else(|| Error::invalid(format!("{path}: F"), "must be a list of rows of numbers"))?;
            if arr.iter().all(|x| !x.is_array()) {
                vec![arr.iter().enumerate().map(|(j, x)| number(path, num(x), &format!("[{j}]"))).collect::<Result<_>>()?]
            } else {
                arr.iter()
                    .enumerate()
                    .map(|(i, r)| {
                        let r = r.as_array().ok_or_else(|| Error::invalid(format!("{path}: F[{i}]"), "must be a row (a list of numbers)"))?;
                        r.iter().enumerate().map(|(j, x)| number(path, num(x), &format!("[{i}][{j}]"))).collect()
                    })
                    .collect::<Result<_>>()?
            }
        }
    };
    to_matrix(path, rows)
}

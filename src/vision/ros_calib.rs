//! Rigs from the calibrations robotics labs already have: two ROS `camera_info`
//! YAML files (the `camera_calibration_parsers` format), with the stereo extrinsic
//! from the rectification and projection matrices `stereo_calibrate` writes, and
//! Kalibr's `camchain.yaml`. ROS and Kalibr work in metres, tendonscope in mm. The
//! base frame is left unknown (`register-base` finds it).

use super::camera::Camera;
use super::rig::{nearest_rotation, pose, Rig};
use nalgebra::{Matrix3, Matrix4, Vector3};
use serde::Deserialize;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum CalibImportError {
    #[error("cannot read {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("{path}: field `{field}` {reason}")]
    Field {
        path: String,
        field: String,
        reason: String,
    },
}

/// A matrix as camera_info writes it.
#[derive(Debug, Deserialize)]
struct RosMatrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

/// The fields of a camera_info YAML tendonscope reads (others are ignored).
#[derive(Debug, Deserialize)]
struct CameraInfoFile {
    image_width: u32,
    image_height: u32,
    camera_matrix: RosMatrix,
    distortion_model: String,
    distortion_coefficients: RosMatrix,
    rectification_matrix: Option<RosMatrix>,
    projection_matrix: Option<RosMatrix>,
}

/// One camera of a Kalibr camchain.
#[derive(Debug, Deserialize)]
struct KalibrCamera {
    camera_model: String,
    intrinsics: Vec<f64>,
    distortion_model: String,
    distortion_coeffs: Vec<f64>,
    resolution: Vec<u32>,
    #[serde(rename = "T_cn_cnm1")]
    t_cn_cnm1: Option<Vec<Vec<f64>>>,
}

fn read_text(path: &Path) -> Result<String, CalibImportError> {
    std::fs::read_to_string(path).map_err(|e| CalibImportError::Read {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}

fn field(path: &Path, field: &str, reason: String) -> CalibImportError {
    CalibImportError::Field {
        path: path.display().to_string(),
        field: field.to_string(),
        reason,
    }
}

/// A `rows × cols` matrix of finite numbers, row-major.
fn matrix(
    path: &Path,
    name: &str,
    m: &RosMatrix,
    rows: usize,
    cols: usize,
) -> Result<Vec<f64>, CalibImportError> {
    if m.rows != rows || m.cols != cols || m.data.len() != rows * cols {
        return Err(field(
            path,
            name,
            format!(
                "must be {rows}x{cols} with {} values, got {}x{} with {}",
                rows * cols,
                m.rows,
                m.cols,
                m.data.len()
            ),
        ));
    }
    if m.data.iter().any(|v| !v.is_finite()) {
        return Err(field(
            path,
            name,
            "has a value that is not a finite number".into(),
        ));
    }
    Ok(m.data.clone())
}

/// The distortion models OpenCV's pinhole model takes: `plumb_bob`/`radtan` (k1 k2
/// p1 p2 [k3]) and `rational_polynomial` (8). Fisheye models are refused by name.
fn distortion(
    path: &Path,
    name: &str,
    model: &str,
    d: &[f64],
) -> Result<Vec<f64>, CalibImportError> {
    let ok = match model {
        "plumb_bob" | "radtan" => matches!(d.len(), 4 | 5),
        "rational_polynomial" => d.len() == 8,
        "none" => d.is_empty(),
        other => {
            return Err(field(
                path,
                name,
                format!("`{other}` cannot be taken: tendonscope uses OpenCV's pinhole model (plumb_bob / radtan, rational_polynomial)"),
            ))
        }
    };
    if !ok || d.iter().any(|v| !v.is_finite()) {
        return Err(field(
            path,
            name,
            format!(
                "{model} needs 4, 5 (or 8 for rational_polynomial) finite coefficients, got {}",
                d.len()
            ),
        ));
    }
    Ok(d.to_vec())
}

/// A rotation within 1e-3 of orthonormal (re-orthonormalised), else refused.
fn rotation(path: &Path, name: &str, r: Matrix3<f64>) -> Result<Matrix3<f64>, CalibImportError> {
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if err > 1e-3 || r.determinant() < 0.0 {
        return Err(field(
            path,
            name,
            format!(
                "is not a rotation (|RᵀR − I| = {err:.2e}, det = {:.4})",
                r.determinant()
            ),
        ));
    }
    Ok(nearest_rotation(&r))
}

struct CameraInfo {
    size: (u32, u32),
    camera: Camera,
    rectification: Matrix3<f64>,
    projection: Option<Vec<f64>>,
}

fn camera_info(path: &Path) -> Result<CameraInfo, CalibImportError> {
    let f: CameraInfoFile =
        serde_saphyr::from_str(&read_text(path)?).map_err(|e| CalibImportError::Read {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
    let k = Matrix3::from_row_slice(&matrix(path, "camera_matrix", &f.camera_matrix, 3, 3)?);
    let dm = &f.distortion_coefficients;
    let d = distortion(path, "distortion_model", &f.distortion_model, &dm.data)?;
    let camera = Camera::new(k, &d).map_err(|e| field(path, "camera_matrix", e))?;
    let rectification = match &f.rectification_matrix {
        Some(m) => rotation(
            path,
            "rectification_matrix",
            Matrix3::from_row_slice(&matrix(path, "rectification_matrix", m, 3, 3)?),
        )?,
        None => Matrix3::identity(),
    };
    let projection = f
        .projection_matrix
        .as_ref()
        .map(|m| matrix(path, "projection_matrix", m, 3, 4))
        .transpose()?;
    Ok(CameraInfo {
        size: (f.image_width, f.image_height),
        camera,
        rectification,
        projection,
    })
}

/// A rig from two camera_info files. The extrinsic comes from the rectification
/// (`R1`, `R2`) and the right projection's baseline (`Tx = −f'·B`): the rectified
/// right camera sits at `(B, 0, 0)` in the rectified left frame, so
/// `R = R2ᵀ R1` and `T = −R2ᵀ (B, 0, 0)ᵀ`.
pub fn from_camera_info(left: &Path, right: &Path) -> Result<Rig, CalibImportError> {
    let l = camera_info(left)?;
    let r = camera_info(right)?;
    if l.size != r.size {
        return Err(field(
            right,
            "image_width",
            format!(
                "{}x{} differs from the left camera's {}x{}",
                r.size.0, r.size.1, l.size.0, l.size.1
            ),
        ));
    }
    let p = r.projection.ok_or_else(|| {
        field(
            right,
            "projection_matrix",
            "is missing: the baseline is read from it".into(),
        )
    })?;
    let (fx, tx) = (p[0], p[3]);
    if !(fx > 0.0) || tx == 0.0 {
        return Err(field(right, "projection_matrix", format!("carries no baseline (P[0][3] = {tx}): give the right camera's matrix from a stereo calibration")));
    }
    let baseline_mm = -tx / fx * 1e3;
    let rot = r.rectification.transpose() * l.rectification;
    let t = -(r.rectification.transpose() * Vector3::new(baseline_mm, 0.0, 0.0));
    Ok(Rig {
        image_width: l.size.0,
        image_height: l.size.1,
        left: l.camera,
        right: r.camera,
        right_from_left: pose(rot, t),
        left_from_base: None,
        base_covariance: None,
        rms_left_px: None,
        rms_right_px: None,
        rms_stereo_px: None,
    })
}

/// A rig from Kalibr's camchain (cam0 left, cam1 right; `T_cn_cnm1` maps cam0
/// coordinates to cam1's, in metres).
pub fn from_kalibr(path: &Path) -> Result<Rig, CalibImportError> {
    let all: std::collections::BTreeMap<String, KalibrCamera> =
        serde_saphyr::from_str(&read_text(path)?).map_err(|e| CalibImportError::Read {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
    let get = |name: &str| {
        all.get(name).ok_or_else(|| {
            field(
                path,
                name,
                "is missing (cam0 is the left camera, cam1 the right)".into(),
            )
        })
    };
    let (c0, c1) = (get("cam0")?, get("cam1")?);
    let camera = |name: &str, c: &KalibrCamera| -> Result<Camera, CalibImportError> {
        if c.camera_model != "pinhole" {
            return Err(field(
                path,
                &format!("{name}.camera_model"),
                format!("`{}` cannot be taken (pinhole only)", c.camera_model),
            ));
        }
        let i = &c.intrinsics;
        if i.len() != 4 || i.iter().any(|v| !v.is_finite()) {
            return Err(field(
                path,
                &format!("{name}.intrinsics"),
                format!("must be [fu, fv, pu, pv], got {} values", i.len()),
            ));
        }
        let k = Matrix3::new(i[0], 0.0, i[2], 0.0, i[1], i[3], 0.0, 0.0, 1.0);
        let d = distortion(
            path,
            &format!("{name}.distortion_model"),
            &c.distortion_model,
            &c.distortion_coeffs,
        )?;
        Camera::new(k, &d).map_err(|e| field(path, &format!("{name}.intrinsics"), e))
    };
    let (left, right) = (camera("cam0", c0)?, camera("cam1", c1)?);
    if c0.resolution.len() != 2 || c0.resolution != c1.resolution {
        return Err(field(
            path,
            "cam1.resolution",
            format!(
                "{:?} must equal cam0's {:?} ([width, height])",
                c1.resolution, c0.resolution
            ),
        ));
    }
    let t = c1
        .t_cn_cnm1
        .as_ref()
        .ok_or_else(|| field(path, "cam1.T_cn_cnm1", "is missing".into()))?;
    if t.len() != 4
        || t.iter()
            .any(|row| row.len() != 4 || row.iter().any(|v| !v.is_finite()))
    {
        return Err(field(
            path,
            "cam1.T_cn_cnm1",
            "must be a 4x4 matrix of numbers".into(),
        ));
    }
    let m = Matrix4::from_fn(|i, j| t[i][j]);
    let rot = rotation(
        path,
        "cam1.T_cn_cnm1",
        m.fixed_view::<3, 3>(0, 0).into_owned(),
    )?;
    let trans = Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]) * 1e3;
    Ok(Rig {
        image_width: c0.resolution[0],
        image_height: c0.resolution[1],
        left,
        right,
        right_from_left: pose(rot, trans),
        left_from_base: None,
        base_covariance: None,
        rms_left_px: None,
        rms_right_px: None,
        rms_stereo_px: None,
    })
}

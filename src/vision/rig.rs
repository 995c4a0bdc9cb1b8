//! The stereo rig file `rig.yaml` (INTERFACES.md), read and written through OpenCV's
//! FileStorage so that OpenCV in C++ and Python reads our files and we read theirs.

use super::camera::Camera;
use super::cvt::{mat3, mat_from_rows, to_dmatrix};
use nalgebra::{IsometryMatrix3, Matrix3, Matrix6, Rotation3, Translation3, Vector2, Vector3};
use opencv::core::{FileNode, FileStorage, FileStorage_Mode};
use opencv::prelude::*;
use std::path::Path;

/// A rotation read from a file must be orthonormal to this tolerance (|RᵀR − I|,
/// largest element): real calibrations often store one at float precision
/// (≈ 1e-7 … 1e-4); such a matrix is replaced by the nearest rotation, with a warning.
const ROTATION_TOLERANCE: f64 = 1e-3;
/// Closer than this it is a rotation stored at double precision, taken as it is.
const ROTATION_EXACT: f64 = 1e-9;
/// A covariance read from a file must be symmetric to this share of its largest
/// element.
const SYMMETRY_TOLERANCE: f64 = 1e-6;

#[derive(Debug, thiserror::Error)]
pub enum RigError {
    #[error("cannot open rig file {path}: {reason}")]
    Open { path: String, reason: String },
    #[error("rig file {path}: field `{field}` {reason}")]
    Field {
        path: String,
        field: &'static str,
        reason: String,
    },
    #[error("rig file {path}: {reason}")]
    Write { path: String, reason: String },
}

/// A rigid transform `x_to = R x_from + t` (t in mm), named by its frames
/// (`left_from_base`): nalgebra's isometry with a rotation matrix.
pub type Pose = IsometryMatrix3<f64>;

/// A pose from a rotation matrix (orthonormal, as checked where it is read) and a
/// translation (mm).
pub fn pose(r: Matrix3<f64>, t_mm: Vector3<f64>) -> Pose {
    Pose::from_parts(
        Translation3::from(t_mm),
        Rotation3::from_matrix_unchecked(r),
    )
}

/// Points as vectors: the project keeps 3-D points as `Vector3` (mm).
pub trait PoseExt {
    /// `R p + t`.
    fn apply(&self, p: &Vector3<f64>) -> Vector3<f64>;
}

impl PoseExt for Pose {
    fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation.vector
    }
}

/// The covariance of the base frame's error as a small motion of the base in its
/// own frame: `x_left = base_R (exp([ω]×) x_base + τ) + base_t`, in the order
/// (ω rad, τ mm) — the 6 × 6 `base_cov` of the rig file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseCovariance(pub Matrix6<f64>);

impl BaseCovariance {
    /// The base pose moved by `delta` = (ω rad, τ mm), as the covariance describes.
    pub fn moved(base: &Pose, delta: &[f64; 6]) -> Pose {
        let turn = Rotation3::new(Vector3::new(delta[0], delta[1], delta[2]));
        let shift = Vector3::new(delta[3], delta[4], delta[5]);
        pose(
            base.rotation.matrix() * turn.matrix(),
            base.translation.vector + base.rotation * shift,
        )
    }
}

/// One of the rig's two cameras.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum View {
    Left,
    Right,
}

impl View {
    pub const BOTH: [View; 2] = [View::Left, View::Right];

    /// 0 for the left camera, 1 for the right (the order of per-view arrays).
    pub fn index(self) -> usize {
        match self {
            View::Left => 0,
            View::Right => 1,
        }
    }
}

/// A calibrated stereo pair plus, once registered, the catheter's base frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    pub image_width: u32,
    pub image_height: u32,
    pub left: Camera,
    pub right: Camera,
    /// `x_right = R x_left + T` (OpenCV's stereoCalibrate convention).
    pub right_from_left: Pose,
    /// `x_left = base_R x_base + base_t`; `None` until the base is registered.
    pub left_from_base: Option<Pose>,
    /// How uncertain the base frame is, where `register-base` measured it (`base_cov`):
    /// each frame's SDs then carry it. `None` for a frame taken as exact.
    pub base_covariance: Option<BaseCovariance>,
    pub rms_left_px: Option<f64>,
    pub rms_right_px: Option<f64>,
    pub rms_stereo_px: Option<f64>,
}

impl Rig {
    pub fn baseline_mm(&self) -> f64 {
        self.right_from_left.translation.vector.norm()
    }

    /// The base frame, or an error saying that the rig has none yet.
    pub fn base(&self) -> Result<Pose, String> {
        self.left_from_base.ok_or_else(|| {
            "the rig has no base frame (base_R, base_t): run `tendonscope register-base`"
                .to_string()
        })
    }

    /// The camera frame of `view` from the base frame.
    pub fn cam_from_base(&self, view: View) -> Result<Pose, String> {
        let b = self.base()?;
        Ok(match view {
            View::Left => b,
            View::Right => self.right_from_left * b,
        })
    }

    pub fn camera(&self, view: View) -> &Camera {
        match view {
            View::Left => &self.left,
            View::Right => &self.right,
        }
    }

    /// Projects a base-frame point into `view`.
    pub fn project_base(&self, view: View, p_base: &Vector3<f64>) -> Option<Vector2<f64>> {
        let pose = self.cam_from_base(view).ok()?;
        self.camera(view).project(&pose.apply(p_base))
    }

    pub fn load(path: impl AsRef<Path>) -> Result<Self, RigError> {
        let f = RigFile::open(path.as_ref())?;
        let image_width = f.positive_int("image_width")?;
        let image_height = f.positive_int("image_height")?;
        let left = f.camera("K1", "D1")?;
        let right = f.camera("K2", "D2")?;
        let right_from_left = pose(f.rotation("R")?, f.vector3("T")?);
        let left_from_base = match (f.node("base_R")?, f.node("base_t")?) {
            (None, None) => None,
            (Some(_), None) => {
                return Err(f.field("base_t", "is missing while base_R is present".into()))
            }
            (None, Some(_)) => {
                return Err(f.field("base_R", "is missing while base_t is present".into()))
            }
            (Some(_), Some(_)) => Some(pose(f.rotation("base_R")?, f.vector3("base_t")?)),
        };
        let base_covariance = match f.node("base_cov")? {
            None => None,
            Some(_) if left_from_base.is_none() => {
                return Err(f.field(
                    "base_cov",
                    "is present without a base frame (base_R, base_t)".into(),
                ))
            }
            Some(_) => Some(f.covariance6("base_cov")?),
        };
        Ok(Rig {
            image_width,
            image_height,
            left,
            right,
            right_from_left,
            left_from_base,
            base_covariance,
            rms_left_px: f.optional_real("rms_left_px")?,
            rms_right_px: f.optional_real("rms_right_px")?,
            rms_stereo_px: f.optional_real("rms_stereo_px")?,
        })
    }

    /// A rig from a file of two per-camera calibrations with world→camera poses
    /// (OpenCV FileStorage: `image_width`, `image_height`, `K1`, `D1`, `R1`, `T1`,
    /// `K2`, `D2`, `R2`, `T2`; `x_cam = R x_world + T`, mm): `R = R2 R1ᵀ`,
    /// `T = T2 − R T1`, and the base frame is the world frame (origin and axes), to
    /// be refined by `register-base`.
    pub fn load_world_poses(path: impl AsRef<Path>) -> Result<Self, RigError> {
        let f = RigFile::open(path.as_ref())?;
        let image_width = f.positive_int("image_width")?;
        let image_height = f.positive_int("image_height")?;
        let left = f.camera("K1", "D1")?;
        let right = f.camera("K2", "D2")?;
        let left_from_world = pose(f.rotation("R1")?, f.vector3("T1")?);
        let right_from_world = pose(f.rotation("R2")?, f.vector3("T2")?);
        Ok(Rig {
            image_width,
            image_height,
            left,
            right,
            right_from_left: right_from_world * left_from_world.inverse(),
            left_from_base: Some(left_from_world),
            base_covariance: None,
            rms_left_px: None,
            rms_right_px: None,
            rms_stereo_px: None,
        })
    }

    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), RigError> {
        let shown = path.as_ref().display().to_string();
        let werr = |e: opencv::Error| RigError::Write {
            path: shown.clone(),
            reason: e.to_string(),
        };
        let mut fs = FileStorage::new(&shown, FileStorage_Mode::WRITE as i32, "").map_err(werr)?;
        if !fs.is_opened().map_err(werr)? {
            return Err(RigError::Write {
                path: shown,
                reason: "cannot open for writing".into(),
            });
        }
        fs.write_comment(
            "tendonscope stereo rig: x_right = R x_left + T (mm); x_left = base_R x_base + base_t",
            false,
        )
        .map_err(werr)?;
        fs.write_i32("image_width", self.image_width as i32)
            .map_err(werr)?;
        fs.write_i32("image_height", self.image_height as i32)
            .map_err(werr)?;
        for (kn, dn, cam) in [("K1", "D1", &self.left), ("K2", "D2", &self.right)] {
            fs.write_mat(kn, &mat3(&cam.k).map_err(werr)?)
                .map_err(werr)?;
            let n = cam.dist_len.max(5);
            fs.write_mat(dn, &mat_from_rows(1, n, &cam.dist[..n]).map_err(werr)?)
                .map_err(werr)?;
        }
        let t = &self.right_from_left.translation.vector;
        fs.write_mat(
            "R",
            &mat3(self.right_from_left.rotation.matrix()).map_err(werr)?,
        )
        .map_err(werr)?;
        fs.write_mat("T", &mat_from_rows(3, 1, &[t.x, t.y, t.z]).map_err(werr)?)
            .map_err(werr)?;
        if let Some(b) = &self.left_from_base {
            fs.write_mat("base_R", &mat3(b.rotation.matrix()).map_err(werr)?)
                .map_err(werr)?;
            let t = &b.translation.vector;
            fs.write_mat(
                "base_t",
                &mat_from_rows(3, 1, &[t.x, t.y, t.z]).map_err(werr)?,
            )
            .map_err(werr)?;
            if let Some(c) = &self.base_covariance {
                let values: Vec<f64> = (0..6)
                    .flat_map(|r| (0..6).map(move |k| c.0[(r, k)]))
                    .collect();
                fs.write_mat("base_cov", &mat_from_rows(6, 6, &values).map_err(werr)?)
                    .map_err(werr)?;
            }
        }
        for (name, v) in [
            ("rms_left_px", self.rms_left_px),
            ("rms_right_px", self.rms_right_px),
            ("rms_stereo_px", self.rms_stereo_px),
        ] {
            if let Some(v) = v {
                fs.write_f64(name, v).map_err(werr)?;
            }
        }
        fs.release().map_err(werr)?;
        Ok(())
    }
}

/// A rig file opened through FileStorage; every reader names its field in errors.
struct RigFile {
    fs: FileStorage,
    shown: String,
}

impl RigFile {
    fn open(path: &Path) -> Result<RigFile, RigError> {
        let shown = path.display().to_string();
        if !path.exists() {
            return Err(RigError::Open {
                path: shown,
                reason: "no such file".into(),
            });
        }
        let fs = FileStorage::new(&shown, FileStorage_Mode::READ as i32, "").map_err(|e| {
            RigError::Open {
                path: shown.clone(),
                reason: e.to_string(),
            }
        })?;
        if !fs.is_opened().unwrap_or(false) {
            return Err(RigError::Open {
                path: shown,
                reason: "FileStorage could not parse it".into(),
            });
        }
        Ok(RigFile { fs, shown })
    }

    fn field(&self, field: &'static str, reason: String) -> RigError {
        RigError::Field {
            path: self.shown.clone(),
            field,
            reason,
        }
    }

    fn node(&self, name: &'static str) -> Result<Option<FileNode>, RigError> {
        let n = self
            .fs
            .get(name)
            .map_err(|e| self.field(name, e.to_string()))?;
        if n.is_none().unwrap_or(true) {
            Ok(None)
        } else {
            Ok(Some(n))
        }
    }

    fn required(&self, name: &'static str) -> Result<FileNode, RigError> {
        self.node(name)?
            .ok_or_else(|| self.field(name, "is missing".into()))
    }

    fn positive_int(&self, name: &'static str) -> Result<u32, RigError> {
        let v = self
            .required(name)?
            .to_i32()
            .map_err(|e| self.field(name, e.to_string()))?;
        if v <= 0 {
            return Err(self.field(name, format!("must be a positive integer, got {v}")));
        }
        Ok(v as u32)
    }

    fn dmatrix(&self, name: &'static str) -> Result<nalgebra::DMatrix<f64>, RigError> {
        let m = self
            .required(name)?
            .mat()
            .map_err(|e| self.field(name, format!("is not a matrix: {e}")))?;
        to_dmatrix(&m).map_err(|e| self.field(name, e.to_string()))
    }

    /// A `rows × cols` matrix (a column vector may also be stored as a row), finite,
    /// as row-major values.
    fn matrix(&self, name: &'static str, rows: usize, cols: usize) -> Result<Vec<f64>, RigError> {
        let d = self.dmatrix(name)?;
        let ok = (d.nrows() == rows && d.ncols() == cols)
            || (cols == 1 && d.nrows() * d.ncols() == rows);
        if !ok {
            return Err(self.field(
                name,
                format!("must be {rows}x{cols}, got {}x{}", d.nrows(), d.ncols()),
            ));
        }
        if d.iter().any(|v| !v.is_finite()) {
            return Err(self.field(name, "has non-finite values".into()));
        }
        Ok((0..d.nrows())
            .flat_map(|r| (0..d.ncols()).map(move |c| (r, c)))
            .map(|(r, c)| d[(r, c)])
            .collect())
    }

    fn vector3(&self, name: &'static str) -> Result<Vector3<f64>, RigError> {
        let t = self.matrix(name, 3, 1)?;
        Ok(Vector3::new(t[0], t[1], t[2]))
    }

    fn vector_any(&self, name: &'static str) -> Result<Vec<f64>, RigError> {
        let d = self.dmatrix(name)?;
        if d.nrows() != 1 && d.ncols() != 1 {
            return Err(self.field(
                name,
                format!(
                    "must be a row or column vector, got {}x{}",
                    d.nrows(),
                    d.ncols()
                ),
            ));
        }
        Ok(d.iter().cloned().collect())
    }

    fn rotation(&self, name: &'static str) -> Result<Matrix3<f64>, RigError> {
        let r = Matrix3::from_row_slice(&self.matrix(name, 3, 3)?);
        let err = (r.transpose() * r - Matrix3::identity()).amax();
        if err > ROTATION_TOLERANCE || r.determinant() < 0.0 {
            return Err(self.field(
                name,
                format!(
                    "is not a rotation (|RᵀR − I| = {err:.2e}, det = {:.4}; up to {ROTATION_TOLERANCE:.0e} is re-orthonormalised)",
                    r.determinant()
                ),
            ));
        }
        if err <= ROTATION_EXACT {
            return Ok(r);
        }
        let fixed = nearest_rotation(&r);
        tracing::warn!(
            "rig file {}: field `{name}` is not exactly a rotation (|RᵀR − I| = {err:.2e}); \
             using the nearest rotation (changed by {:.2e})",
            self.shown,
            (fixed - r).amax()
        );
        Ok(fixed)
    }

    /// A 6 × 6 covariance: symmetric, its diagonal not negative.
    fn covariance6(&self, name: &'static str) -> Result<BaseCovariance, RigError> {
        let c = Matrix6::from_row_slice(&self.matrix(name, 6, 6)?);
        let asym = (c - c.transpose()).amax();
        if asym > SYMMETRY_TOLERANCE * c.amax() {
            return Err(self.field(
                name,
                format!("is not symmetric (largest |C − Cᵀ| {asym:.2e})"),
            ));
        }
        if let Some(k) = (0..6).find(|k| c[(*k, *k)] < 0.0) {
            return Err(self.field(name, format!("has a negative variance at ({k}, {k})")));
        }
        Ok(BaseCovariance((c + c.transpose()) / 2.0))
    }

    fn camera(&self, kname: &'static str, dname: &'static str) -> Result<Camera, RigError> {
        let k = Matrix3::from_row_slice(&self.matrix(kname, 3, 3)?);
        let d = self.vector_any(dname)?;
        Camera::new(k, &d).map_err(|e| {
            self.field(
                if e.contains("distortion") {
                    dname
                } else {
                    kname
                },
                e,
            )
        })
    }

    fn optional_real(&self, name: &'static str) -> Result<Option<f64>, RigError> {
        match self.node(name)? {
            None => Ok(None),
            Some(n) => n
                .real()
                .map(Some)
                .map_err(|e| self.field(name, e.to_string())),
        }
    }
}

/// The rotation nearest to `m` in the Frobenius norm: U Vᵀ of its SVD.
pub fn nearest_rotation(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let r = u * v_t;
            if r.determinant() < 0.0 {
                let flip = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
                u * flip * v_t
            } else {
                r
            }
        }
        _ => *m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rotation_at_float_precision_becomes_the_nearest_rotation() {
        let r = *Rotation3::from_euler_angles(0.3, -0.2, 1.1).matrix();
        let noisy = r + Matrix3::from_fn(|i, j| 3e-5 * ((i * 3 + j) as f64 - 4.0) / 4.0);
        let fixed = nearest_rotation(&noisy);
        assert!((fixed.transpose() * fixed - Matrix3::identity()).amax() < 1e-12);
        assert!((fixed.determinant() - 1.0).abs() < 1e-12);
        // The correction is of the size of the noise.
        assert!((fixed - r).amax() < 5e-5, "{}", (fixed - r).amax());
    }
}

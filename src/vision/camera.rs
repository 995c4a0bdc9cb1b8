//! A pinhole camera with OpenCV's distortion model (k1 k2 p1 p2 [k3 [k4 k5 k6]]),
//! evaluated in Rust so the per-frame hot path makes no FFI call per point. Tests
//! check it against `cv::projectPoints` and `cv::undistortPoints`.

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

/// Newton steps for undistortion; converges in 3–5 for real lenses, 20 is a safe cap.
const UNDISTORT_MAX_ITER: usize = 20;
/// Stop when the reprojected point is within this many normalised units (~1e-9 px).
const UNDISTORT_TOL: f64 = 1e-12;

#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Intrinsic matrix K (fx, fy, cx, cy; skew allowed).
    pub k: Matrix3<f64>,
    /// Distortion, always stored as 8 values (k1 k2 p1 p2 k3 k4 k5 k6), zeros padded.
    pub dist: [f64; 8],
    /// How many coefficients the file had (kept so a round trip writes the same shape).
    pub dist_len: usize,
}

impl Camera {
    pub fn new(k: Matrix3<f64>, dist: &[f64]) -> Result<Self, String> {
        if !matches!(dist.len(), 0 | 4 | 5 | 8) {
            return Err(format!(
                "distortion must have 4, 5 or 8 coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6]]), got {}",
                dist.len()
            ));
        }
        if !(k[(0, 0)] > 0.0 && k[(1, 1)] > 0.0) || k.iter().any(|v| !v.is_finite()) {
            return Err("camera matrix needs positive finite focal lengths".into());
        }
        let mut d = [0.0; 8];
        d[..dist.len()].copy_from_slice(dist);
        Ok(Camera {
            k,
            dist: d,
            dist_len: dist.len(),
        })
    }

    pub fn fx(&self) -> f64 {
        self.k[(0, 0)]
    }
    pub fn fy(&self) -> f64 {
        self.k[(1, 1)]
    }

    /// Normalised undistorted coordinates → distorted normalised coordinates.
    pub fn distort(&self, p: Vector2<f64>) -> Vector2<f64> {
        let [k1, k2, p1, p2, k3, k4, k5, k6] = self.dist;
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let r4 = r2 * r2;
        let r6 = r4 * r2;
        let numerator = 1.0 + k1 * r2 + k2 * r4 + k3 * r6;
        // Without the rational model's k4–k6 the denominator is 1 exactly: the
        // division (the projection's slowest step) is skipped, the result the same.
        let radial = if k4 == 0.0 && k5 == 0.0 && k6 == 0.0 {
            numerator
        } else {
            numerator / (1.0 + k4 * r2 + k5 * r4 + k6 * r6)
        };
        Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Normalised (distorted) coordinates → pixel.
    pub fn to_pixel(&self, n: Vector2<f64>) -> Vector2<f64> {
        let k = &self.k;
        Vector2::new(
            k[(0, 0)] * n.x + k[(0, 1)] * n.y + k[(0, 2)],
            k[(1, 1)] * n.y + k[(1, 2)],
        )
    }

    /// Pixel → distorted normalised coordinates.
    pub fn from_pixel(&self, px: Vector2<f64>) -> Vector2<f64> {
        let k = &self.k;
        let y = (px.y - k[(1, 2)]) / k[(1, 1)];
        let x = (px.x - k[(0, 2)] - k[(0, 1)] * y) / k[(0, 0)];
        Vector2::new(x, y)
    }

    /// Projects a point in this camera's frame to a pixel (as `cv::projectPoints`).
    /// `None` behind the camera.
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p_cam.z <= 1e-9 {
            return None;
        }
        Some(self.to_pixel(self.distort(Vector2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z))))
    }

    /// Pixel → undistorted normalised coordinates (the ray `(x, y, 1)`), by Newton's
    /// method on the distortion model; exact to ~1e-12.
    pub fn undistort(&self, px: Vector2<f64>) -> Vector2<f64> {
        let target = self.from_pixel(px);
        let mut x = target;
        for _ in 0..UNDISTORT_MAX_ITER {
            let f = self.distort(x) - target;
            if f.norm() < UNDISTORT_TOL {
                break;
            }
            let h = 1e-7;
            let jx = (self.distort(x + Vector2::new(h, 0.0))
                - self.distort(x - Vector2::new(h, 0.0)))
                / (2.0 * h);
            let jy = (self.distort(x + Vector2::new(0.0, h))
                - self.distort(x - Vector2::new(0.0, h)))
                / (2.0 * h);
            let j = Matrix2::from_columns(&[jx, jy]);
            match j.try_inverse() {
                Some(inv) => x -= inv * f,
                None => break,
            }
        }
        x
    }

    /// Unit viewing ray through a pixel, in the camera frame.
    pub fn ray(&self, px: Vector2<f64>) -> Vector3<f64> {
        let n = self.undistort(px);
        Vector3::new(n.x, n.y, 1.0).normalize()
    }
}

/// Projects points with OpenCV's own `cv::projectPoints` (reference for tests and
/// for checks against files OpenCV made).
pub fn project_points_cv(
    cam: &Camera,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    points: &[Vector3<f64>],
) -> opencv::Result<Vec<Vector2<f64>>> {
    use opencv::core::{Point2d, Point3d, Vector};
    let obj: Vector<Point3d> = points.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
    let mut rvec = opencv::core::Mat::default();
    opencv::calib3d::rodrigues(
        &super::cvt::mat3(r)?,
        &mut rvec,
        &mut opencv::core::Mat::default(),
    )?;
    let tvec = super::cvt::vec3_col(t)?;
    let k = super::cvt::mat3(&cam.k)?;
    let d = super::cvt::mat_from_rows(1, cam.dist_len.max(5), &cam.dist[..cam.dist_len.max(5)])?;
    let mut out: Vector<Point2d> = Vector::new();
    opencv::calib3d::project_points_def(&obj, &rvec, &tvec, &k, &d, &mut out)?;
    let _ = out.len();
    Ok(out.iter().map(|p| Vector2::new(p.x, p.y)).collect())
}

//! Stereo correspondence of two ordered centrelines through the epipolar geometry,
//! and triangulation with OpenCV. Points where the curve runs along the epipolar
//! lines carry no depth and are skipped instead of exploding.

use super::rig::{Rig, View};
use nalgebra::{Vector2, Vector3};
use opencv::core::{Mat, Point2d, Vector};
use opencv::prelude::*;

/// A match needs the right curve to cross the epipolar line at least this steeply.
const MIN_EPIPOLAR_ANGLE_DEG: f64 = 12.0;

/// Undistorted normalised coordinates of a polyline seen in `view`.
pub fn normalise(rig: &Rig, view: View, px: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    px.iter().map(|p| rig.camera(view).undistort(*p)).collect()
}

/// Matches left points to the right polyline (both normalised) by intersecting each
/// left point's epipolar line with the right curve, keeping order along the curve.
pub fn match_epipolar(
    rig: &Rig,
    left: &[Vector2<f64>],
    right: &[Vector2<f64>],
) -> Vec<(Vector2<f64>, Vector2<f64>)> {
    // The essential matrix [t]ₓ R.
    let e = rig.right_from_left.translation.vector.cross_matrix()
        * rig.right_from_left.rotation.matrix();
    let min_sin = MIN_EPIPOLAR_ANGLE_DEG.to_radians().sin();
    let mut out = Vec::new();
    let mut from = 0usize;
    for l in left {
        let line = e * Vector3::new(l.x, l.y, 1.0);
        let norm = line.x.hypot(line.y);
        if norm < 1e-12 {
            continue;
        }
        let dist = |p: &Vector2<f64>| (line.x * p.x + line.y * p.y + line.z) / norm;
        let mut found = None;
        for j in from..right.len().saturating_sub(1) {
            let (a, b) = (dist(&right[j]), dist(&right[j + 1]));
            if a == 0.0 || (a < 0.0) != (b < 0.0) {
                let seg = right[j + 1] - right[j];
                let len = seg.norm();
                if len < 1e-12 {
                    continue;
                }
                // |sin| of the angle between the segment and the epipolar line.
                let sin = (a - b).abs() / len;
                if sin >= min_sin {
                    let f = a / (a - b);
                    found = Some((j, right[j] + seg * f));
                }
                break;
            }
        }
        if let Some((j, r)) = found {
            from = j;
            out.push((*l, r));
        }
    }
    out
}

/// Triangulates normalised correspondences with `cv::triangulatePoints`, in the left
/// camera frame (mm).
pub fn triangulate(
    rig: &Rig,
    pairs: &[(Vector2<f64>, Vector2<f64>)],
) -> opencv::Result<Vec<Vector3<f64>>> {
    if pairs.is_empty() {
        return Ok(Vec::new());
    }
    let p1 = Mat::from_slice_2d(&[
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ])?;
    let (r, t) = (
        rig.right_from_left.rotation.matrix(),
        &rig.right_from_left.translation.vector,
    );
    let p2 = Mat::from_slice_2d(&[
        [r[(0, 0)], r[(0, 1)], r[(0, 2)], t.x],
        [r[(1, 0)], r[(1, 1)], r[(1, 2)], t.y],
        [r[(2, 0)], r[(2, 1)], r[(2, 2)], t.z],
    ])?;
    let a: Vector<Point2d> = pairs.iter().map(|(l, _)| Point2d::new(l.x, l.y)).collect();
    let b: Vector<Point2d> = pairs.iter().map(|(_, r)| Point2d::new(r.x, r.y)).collect();
    let mut x4 = Mat::default();
    opencv::calib3d::triangulate_points(&p1, &p2, &a, &b, &mut x4)?;
    let mut out = Vec::with_capacity(pairs.len());
    for i in 0..x4.cols() {
        let w = *x4.at_2d::<f64>(3, i)?;
        if w.abs() < 1e-12 {
            continue;
        }
        out.push(Vector3::new(
            *x4.at_2d::<f64>(0, i)? / w,
            *x4.at_2d::<f64>(1, i)? / w,
            *x4.at_2d::<f64>(2, i)? / w,
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::rig::{pose, PoseExt};
    use crate::vision::Camera;
    use nalgebra::{Matrix3, Rotation3};

    /// Two ideal cameras 60 mm apart, toed in 4° each, no distortion.
    fn rig() -> Rig {
        let k = Matrix3::new(800.0, 0.0, 320.0, 0.0, 800.0, 240.0, 0.0, 0.0, 1.0);
        let r = Rotation3::from_euler_angles(0.0, -8f64.to_radians(), 0.0);
        Rig {
            image_width: 640,
            image_height: 480,
            left: Camera::new(k, &[0.0; 5]).unwrap(),
            right: Camera::new(k, &[0.0; 5]).unwrap(),
            right_from_left: pose(*r.matrix(), Vector3::new(-60.0, 0.0, 4.0)),
            left_from_base: None,
            base_covariance: None,
            rms_left_px: None,
            rms_right_px: None,
            rms_stereo_px: None,
        }
    }

    /// A curve in the left camera frame that runs mostly down the image (across the
    /// horizontal epipolar lines), 400 mm away, bending in depth.
    fn curve() -> Vec<Vector3<f64>> {
        (0..60)
            .map(|i| {
                let s = i as f64 * 2.0;
                Vector3::new(5.0 + 0.002 * s * s, -60.0 + s, 400.0 + 0.004 * s * s)
            })
            .collect()
    }

    fn image_of(rig: &Rig, view: View, pts: &[Vector3<f64>]) -> Vec<Vector2<f64>> {
        let to = match view {
            View::Left => pose(Matrix3::identity(), Vector3::zeros()),
            View::Right => rig.right_from_left,
        };
        pts.iter()
            .map(|p| rig.camera(view).project(&to.apply(p)).unwrap())
            .collect()
    }

    #[test]
    fn matched_and_triangulated_points_lie_on_the_true_curve() {
        let rig = rig();
        let truth = curve();
        let l = normalise(&rig, View::Left, &image_of(&rig, View::Left, &truth));
        let r = normalise(&rig, View::Right, &image_of(&rig, View::Right, &truth));
        let pairs = match_epipolar(&rig, &l, &r);
        assert!(pairs.len() >= 55, "{} of 60 matched", pairs.len());
        let pts = triangulate(&rig, &pairs).unwrap();
        assert_eq!(pts.len(), pairs.len());
        for p in &pts {
            // Distance to the true polyline (2 mm samples of a gentle curve): the
            // match interpolates linearly along the right curve, a chord error of
            // well under 0.01 mm here.
            let d = truth
                .windows(2)
                .map(|w| {
                    let (a, b) = (w[0], w[1]);
                    let t = ((p - a).dot(&(b - a)) / (b - a).norm_squared()).clamp(0.0, 1.0);
                    (p - (a + (b - a) * t)).norm()
                })
                .fold(f64::MAX, f64::min);
            assert!(d < 0.01, "{p} is {d} mm off the curve");
        }
    }

    #[test]
    fn a_curve_along_the_epipolar_lines_is_not_matched() {
        // Horizontal in both images: every epipolar line meets it at a grazing angle.
        let rig = rig();
        let truth: Vec<Vector3<f64>> = (0..40)
            .map(|i| Vector3::new(-40.0 + 2.0 * i as f64, 0.0, 400.0))
            .collect();
        let l = normalise(&rig, View::Left, &image_of(&rig, View::Left, &truth));
        let r = normalise(&rig, View::Right, &image_of(&rig, View::Right, &truth));
        assert!(match_epipolar(&rig, &l, &r).is_empty());
    }
}

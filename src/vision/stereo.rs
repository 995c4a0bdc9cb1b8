//! Stereo correspondence of two ordered centrelines through the epipolar geometry,
//! and triangulation with OpenCV. Points where the curve runs along the epipolar
//! lines carry no depth and are skipped instead of exploding.

use super::rig::Rig;
use nalgebra::{Matrix3, Vector2, Vector3};
use opencv::core::{Mat, Point2d, Vector};
use opencv::prelude::*;

/// A match needs the right curve to cross the epipolar line at least this steeply.
const MIN_EPIPOLAR_ANGLE_DEG: f64 = 12.0;

fn skew(t: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0)
}

/// Undistorted normalised coordinates of a polyline.
pub fn normalise(rig: &Rig, side: usize, px: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    px.iter().map(|p| rig.camera(side).undistort(*p)).collect()
}

/// Matches left points to the right polyline (both normalised) by intersecting each
/// left point's epipolar line with the right curve, keeping order along the curve.
pub fn match_epipolar(
    rig: &Rig,
    left: &[Vector2<f64>],
    right: &[Vector2<f64>],
) -> Vec<(Vector2<f64>, Vector2<f64>)> {
    let e = skew(&rig.right_from_left.t_mm) * rig.right_from_left.r;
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
    let (r, t) = (&rig.right_from_left.r, &rig.right_from_left.t_mm);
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

//! Constant-curvature kinematics in the base frame, written through `sin x / x` and
//! `(1 − cos x)/x` so that a straight catheter (κ → 0) is no special case.

use super::load::Configuration;
use nalgebra::{Matrix3, Vector3};

/// Below this |x| the series forms are used (their error is ~x⁶/5040, far under 1e-15).
const SERIES_BELOW: f64 = 1e-3;

fn sinc(x: f64) -> f64 {
    if x.abs() < SERIES_BELOW {
        let x2 = x * x;
        1.0 - x2 / 6.0 + x2 * x2 / 120.0
    } else {
        x.sin() / x
    }
}

/// (1 − cos x)/x.
fn versinc(x: f64) -> f64 {
    if x.abs() < SERIES_BELOW {
        let x2 = x * x;
        x / 2.0 - x * x2 / 24.0 + x * x2 * x2 / 720.0
    } else {
        (1.0 - x.cos()) / x
    }
}

/// Position and orientation of the centreline at arc length `s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcFrame {
    pub point_mm: Vector3<f64>,
    /// Unit tangent, towards the tip.
    pub tangent: Vector3<f64>,
    /// Unit normal in the bending plane (towards the centre of curvature, or `d` when straight).
    pub normal: Vector3<f64>,
    /// Unit binormal, perpendicular to the bending plane.
    pub binormal: Vector3<f64>,
}

impl ArcFrame {
    /// The frame at the base of a straight tube bent towards x.
    const BASE: ArcFrame = ArcFrame {
        point_mm: Vector3::new(0.0, 0.0, 0.0),
        tangent: Vector3::new(0.0, 0.0, 1.0),
        normal: Vector3::new(1.0, 0.0, 0.0),
        binormal: Vector3::new(0.0, 1.0, 0.0),
    };
}

/// The centreline point at arc length `s_mm` (0 = base, `Lc` = tip).
pub fn arc_point(q: &Configuration, s_mm: f64) -> Vector3<f64> {
    let (sp, cp) = q.phi_rad.sin_cos();
    let a = q.theta_rad * s_mm / q.length_mm; // κ s
    let radial = s_mm * versinc(a);
    let axial = s_mm * sinc(a);
    Vector3::new(radial * cp, radial * sp, axial)
}

/// Point and moving frame at `samples + 1` arc lengths evenly spaced from the base
/// to the tip: [`arc_frame`] at each, the bending plane's direction computed once
/// and each angle's sine and cosine once (the image model's every evaluation).
pub fn arc_frames(q: &Configuration, samples: usize) -> Vec<ArcFrame> {
    arc_frames_iter(q, samples).collect()
}

/// [`arc_frames`] for a number of samples fixed at compile time, on the stack (`N`
/// frames: `N − 1` samples).
pub fn arc_frames_array<const N: usize>(q: &Configuration) -> [ArcFrame; N] {
    let mut frames = arc_frames_iter(q, N.saturating_sub(1));
    std::array::from_fn(|_| frames.next().unwrap_or(ArcFrame::BASE))
}

fn arc_frames_iter(q: &Configuration, samples: usize) -> impl Iterator<Item = ArcFrame> + '_ {
    let (sp, cp) = q.phi_rad.sin_cos();
    let d = Vector3::new(cp, sp, 0.0);
    let z = Vector3::z();
    // Each sample's angle is the last one's plus a fixed step: its sine and cosine by
    // angle addition (40 steps leave an error of ~1e-14).
    let (s_step, c_step) = (q.theta_rad / samples.max(1) as f64).sin_cos();
    let (mut sa, mut ca) = (0.0f64, 1.0f64);
    (0..=samples).map(move |i| {
        let s_mm = q.length_mm * i as f64 / samples as f64;
        let a = q.theta_rad * s_mm / q.length_mm;
        if i > 0 {
            (sa, ca) = (sa * c_step + ca * s_step, ca * c_step - sa * s_step);
        }
        // As sinc and versinc, from the sine and cosine at hand.
        let (sinc_a, versinc_a) = if a.abs() < SERIES_BELOW {
            (sinc(a), versinc(a))
        } else {
            (sa / a, (1.0 - ca) / a)
        };
        let radial = s_mm * versinc_a;
        ArcFrame {
            point_mm: Vector3::new(radial * cp, radial * sp, s_mm * sinc_a),
            tangent: d * sa + z * ca,
            normal: d * ca - z * sa,
            binormal: Vector3::new(-sp, cp, 0.0),
        }
    })
}

/// Point and moving frame at arc length `s_mm`.
pub fn arc_frame(q: &Configuration, s_mm: f64) -> ArcFrame {
    let (sp, cp) = q.phi_rad.sin_cos();
    let d = Vector3::new(cp, sp, 0.0);
    let z = Vector3::z();
    let a = q.theta_rad * s_mm / q.length_mm;
    let (sa, ca) = a.sin_cos();
    ArcFrame {
        point_mm: arc_point(q, s_mm),
        tangent: d * sa + z * ca,
        normal: d * ca - z * sa,
        binormal: Vector3::new(-sp, cp, 0.0),
    }
}

/// Tip position and tangent `(sin θ) d + (cos θ) z`.
pub fn tip_pose(q: &Configuration) -> (Vector3<f64>, Vector3<f64>) {
    let f = arc_frame(q, q.length_mm);
    (f.point_mm, f.tangent)
}

impl ArcFrame {
    /// Rotation whose columns are (normal, binormal, tangent): cross-section axes.
    pub fn rotation(&self) -> Matrix3<f64> {
        Matrix3::from_columns(&[self.normal, self.binormal, self.tangent])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evenly_spaced_frames_equal_the_frame_at_each_length() {
        for (theta, phi, length) in [
            (0.0, 0.0, 160.0),
            (1e-5, 40.0, 150.0),
            (37.0, 250.0, 151.0),
            (179.0, 90.0, 20.0),
        ] {
            let q = Configuration::from_degrees(theta, phi, length);
            let frames = arc_frames(&q, 40);
            assert_eq!(frames.len(), 41);
            for (i, f) in frames.iter().enumerate() {
                let want = arc_frame(&q, q.length_mm * i as f64 / 40.0);
                for (a, b) in [
                    (f.point_mm, want.point_mm),
                    (f.tangent, want.tangent),
                    (f.normal, want.normal),
                    (f.binormal, want.binormal),
                ] {
                    assert!((a - b).norm() < 1e-12, "{q:?} sample {i}: {a:?} vs {b:?}");
                }
            }
        }
    }
}

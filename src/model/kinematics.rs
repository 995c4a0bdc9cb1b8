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

/// The centreline point at arc length `s_mm` (0 = base, `Lc` = tip).
pub fn arc_point(q: &Configuration, s_mm: f64) -> Vector3<f64> {
    let (sp, cp) = q.phi_rad.sin_cos();
    let a = q.theta_rad * s_mm / q.length_mm; // κ s
    let radial = s_mm * versinc(a);
    let axial = s_mm * sinc(a);
    Vector3::new(radial * cp, radial * sp, axial)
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

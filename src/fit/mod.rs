//! Fitting the constant-curvature arc to 3-D centreline points in the base frame.
//! The arc starts at the base origin tangent to z, so its plane contains z and the
//! circle is tangent there: a closed-form least-squares fit of the bending plane and
//! the curvature, written through the curvature vector so that a straight catheter is
//! no special case. Depends on the model only (nalgebra), never on OpenCV.

pub mod lsq;

use crate::model::{arc_point, Configuration};
use nalgebra::Vector3;

/// An arc fitted to points, with its goodness of fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcFit {
    pub configuration: Configuration,
    /// RMS distance of the points from the fitted arc (mm).
    pub rms_mm: f64,
    pub points: usize,
}

/// Distance from `p` to the arc `q`, searched over `samples` points and refined.
pub fn distance_to_arc(q: &Configuration, p: &Vector3<f64>, samples: usize) -> f64 {
    let mut best = (f64::MAX, 0.0);
    for i in 0..=samples {
        let s = q.length_mm * i as f64 / samples as f64;
        let d = (arc_point(q, s) - p).norm();
        if d < best.0 {
            best = (d, s);
        }
    }
    // Golden-section refinement around the best sample.
    let h = q.length_mm / samples as f64;
    let (mut a, mut b) = ((best.1 - h).max(0.0), (best.1 + h).min(q.length_mm));
    // 20 golden-section steps shrink the bracket by 0.618^20 ≈ 7e-5 (µm at this scale).
    for _ in 0..20 {
        let m1 = a + (b - a) * 0.382;
        let m2 = a + (b - a) * 0.618;
        if (arc_point(q, m1) - p).norm() < (arc_point(q, m2) - p).norm() {
            b = m2;
        } else {
            a = m1;
        }
    }
    (arc_point(q, (a + b) / 2.0) - p).norm().min(best.0)
}

/// Fits θ, ϕ, Lc to points ordered from base to tip. `tip` (if known) sets the length;
/// otherwise the farthest point does.
pub fn fit_arc(points: &[Vector3<f64>], tip: Option<&Vector3<f64>>) -> Option<ArcFit> {
    if points.len() < 3 {
        return None;
    }
    // Bending plane: the direction of the points' horizontal displacement, weighted by
    // height so that points near the base (little displacement) count less.
    let (mut sx, mut sy) = (0.0, 0.0);
    for p in points {
        sx += p.x;
        sy += p.y;
    }
    let phi = if sx.hypot(sy) > 1e-9 {
        sy.atan2(sx)
    } else {
        0.0
    };
    let (sp, cp) = phi.sin_cos();
    // In-plane: ρ along d, z along the axis; the circle tangent to z at the origin
    // satisfies ρ² + z² = 2 R ρ, i.e. κ (ρ² + z²) = 2 ρ: linear least squares in κ.
    let (mut num, mut den) = (0.0, 0.0);
    for p in points {
        let rho = p.x * cp + p.y * sp;
        let r2 = rho * rho + p.z * p.z;
        num += 2.0 * rho * r2;
        den += r2 * r2;
    }
    let kappa = if den > 0.0 { (num / den).max(0.0) } else { 0.0 };
    let end = tip.copied().unwrap_or_else(|| {
        *points
            .iter()
            .max_by(|a, b| a.norm().total_cmp(&b.norm()))
            .unwrap_or(&points[0])
    });
    let rho_e = end.x * cp + end.y * sp;
    // Arc angle to the end point: angle at the circle's centre (R, 0) in (ρ, z).
    let (theta, length) = if kappa * end.norm() < 1e-6 {
        (kappa * end.z.max(0.0), end.z.max(0.0))
    } else {
        let r = 1.0 / kappa;
        let ang = end.z.atan2(r - rho_e).max(0.0);
        (ang, ang * r)
    };
    if !(length > 0.0) {
        return None;
    }
    let q = Configuration {
        theta_rad: theta,
        phi_rad: phi.rem_euclid(std::f64::consts::TAU),
        length_mm: length,
    };
    let ss: f64 = points
        .iter()
        .map(|p| distance_to_arc(&q, p, 24).powi(2))
        .sum();
    Some(ArcFit {
        configuration: q,
        rms_mm: (ss / points.len() as f64).sqrt(),
        points: points.len(),
    })
}

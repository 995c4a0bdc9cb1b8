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

/// Distance from `p` to the arc `q`, in closed form: the arc is part of a circle
/// in the bending plane, so the nearest point of the circle lies towards `p`'s
/// projection onto that plane from the circle's centre, and where that point is
/// not on the arc, one of its ends is nearest.
pub fn distance_to_arc(q: &Configuration, p: &Vector3<f64>) -> f64 {
    let (sp, cp) = q.phi_rad.sin_cos();
    // In the bending plane: ρ along the bend, z along the base axis; w across.
    let (rho, w, z) = (p.x * cp + p.y * sp, -p.x * sp + p.y * cp, p.z);
    let l = q.length_mm;
    let tip = || (arc_point(q, l) - p).norm();
    if q.theta_rad < 1e-9 {
        let t = z.clamp(0.0, l);
        return rho.hypot(w).hypot(z - t);
    }
    let r = l / q.theta_rad;
    // The angle at the centre (r, 0) from the base towards `p`.
    let angle = z.atan2(r - rho);
    if (0.0..=q.theta_rad).contains(&angle) {
        ((r - rho).hypot(z) - r).hypot(w)
    } else {
        p.norm().min(tip())
    }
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
    let ss: f64 = points.iter().map(|p| distance_to_arc(&q, p).powi(2)).sum();
    Some(ArcFit {
        configuration: q,
        rms_mm: (ss / points.len() as f64).sqrt(),
        points: points.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn the_closed_form_distance_to_an_arc_matches_a_dense_search() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for _ in 0..300 {
            let q = Configuration::from_degrees(
                if rng.gen_bool(0.1) {
                    0.0
                } else {
                    rng.gen_range(0.0..180.0)
                },
                rng.gen_range(0.0..360.0),
                rng.gen_range(20.0..200.0),
            );
            let p = Vector3::new(
                rng.gen_range(-150.0..150.0),
                rng.gen_range(-150.0..150.0),
                rng.gen_range(-50.0..200.0),
            );
            // Every 1/20000 of the length: the nearest sample is within 0.005 mm of
            // the nearest point, and so its distance (first order in the step only
            // at an end, second order inside).
            let n = 20_000;
            let dense = (0..=n)
                .map(|i| (arc_point(&q, q.length_mm * i as f64 / n as f64) - p).norm())
                .fold(f64::MAX, f64::min);
            let got = distance_to_arc(&q, &p);
            assert!(
                got <= dense + 1e-9 && dense - got < 0.01,
                "{q:?} {p:?}: {got} vs {dense}"
            );
        }
    }
}

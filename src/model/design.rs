//! The tendon-count design study (paper Fig. 4 and eq. 28): with the paper's no-slack
//! algorithm the peak tension is `C_F γ`, `γ = (k − 1) θ / n`, `C_F = 2 E I /(L0 Ra)`.

use super::robot::Robot;
use serde::Serialize;

/// γ = (k − 1) θ / n (θ in rad), the dimensionless peak-tension factor.
pub fn design_gamma(tendons: usize, theta_rad: f64) -> f64 {
    let k = if tendons <= 2 { tendons as f64 } else { 3.0 };
    (k - 1.0) * theta_rad / tendons as f64
}

/// One row of the design table.
#[derive(Debug, Clone, Serialize)]
pub struct DesignRow {
    pub tendons: usize,
    pub theta_deg: f64,
    pub gamma: f64,
    /// Peak tension for the given robot's geometry and modulus, `C_F γ`.
    pub peak_tension_n: f64,
}

/// γ and peak tension for every n in `tendons` and θ in `thetas_deg`.
pub fn design_table(
    robot: &Robot,
    tendons: impl IntoIterator<Item = usize> + Clone,
    thetas_deg: &[f64],
) -> Vec<DesignRow> {
    let c_f = 2.0 * robot.bending_stiffness_nmm2() / (robot.length_mm * robot.tendon_offset_mm);
    let mut rows = Vec::new();
    for n in tendons {
        for &theta_deg in thetas_deg {
            let gamma = design_gamma(n, theta_deg.to_radians());
            rows.push(DesignRow {
                tendons: n,
                theta_deg,
                gamma,
                peak_tension_n: c_f * gamma,
            });
        }
    }
    rows
}

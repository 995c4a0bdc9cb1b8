//! Slack avoidance (paper eq. 23–25, with the signs corrected as in MODEL-NOTES.md):
//! the centreline length at which no tendon goes slack for a given bend.

use super::load::{Configuration, LoadModel};
use super::ModelError;
use serde::Serialize;

/// How the no-slack length is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "rule", rename_all = "snake_case")]
pub enum SlackRule {
    /// The paper's algorithm: safe for every ϕ, `Lc = L0 − (k−1) I θ /(A Ra)`.
    WorstCase,
    /// Exact for the actual tendon positions: the least tension is exactly zero.
    Exact,
    /// Exact rule plus a preload: the least tension equals `min_tension_n` (no backlash).
    Preload { min_tension_n: f64 },
}

/// A no-slack configuration and its tensions.
#[derive(Debug, Clone, Serialize)]
pub struct NoSlack {
    pub rule: SlackRule,
    pub length_mm: f64,
    pub configuration: Configuration,
    pub tensions_n: Vec<f64>,
}

pub(crate) fn no_slack(
    model: &LoadModel,
    theta_rad: f64,
    phi_rad: f64,
    rule: SlackRule,
) -> Result<NoSlack, ModelError> {
    let r = model.robot();
    if !theta_rad.is_finite() || theta_rad < 0.0 {
        return Err(ModelError::InvalidInput {
            field: "theta",
            reason: format!("must be finite and ≥ 0, got {theta_rad} rad"),
        });
    }
    // (k − 1) I θ / (A Ra): the length the bend alone costs under the worst case.
    let bend_mm =
        (r.k() - 1.0) * r.second_moment_mm4() * theta_rad / (r.area_mm2() * r.tendon_offset_mm);
    let length_mm = if r.tendons == 1 {
        // One tendon: a single reachable length (eq. 16); a preload cannot be chosen.
        if let SlackRule::Preload { .. } = rule {
            return Err(ModelError::Unreachable {
                tendons: 1,
                reason: "a single tendon's tension is fixed by θ; no preload can be chosen".into(),
            });
        }
        model.single_tendon_length_mm(theta_rad)
    } else {
        match rule {
            SlackRule::WorstCase => r.length_mm - bend_mm,
            SlackRule::Exact => r.length_mm + bend_mm * model.cos_alpha_min(phi_rad),
            SlackRule::Preload { min_tension_n } => {
                if !min_tension_n.is_finite() || min_tension_n < 0.0 {
                    return Err(ModelError::InvalidInput {
                        field: "min_tension_n",
                        reason: format!("a preload must be ≥ 0 N, got {min_tension_n}"),
                    });
                }
                let n = r.tendons as f64;
                r.length_mm - n * r.length_mm * min_tension_n / model.ea_n()
                    + bend_mm * model.cos_alpha_min(phi_rad)
            }
        }
    };
    let configuration = Configuration {
        theta_rad,
        phi_rad,
        length_mm,
    };
    let tensions_n = model.tensions(&configuration)?;
    Ok(NoSlack {
        rule,
        length_mm,
        configuration,
        tensions_n,
    })
}

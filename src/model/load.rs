//! The paper's closed-form load model (eq. 13), its inverse (forward statics), tendon
//! elasticity (eq. 6, 26) and the Jacobian (eq. 27), all pull-positive.

use super::robot::Robot;
use super::slack::{NoSlack, SlackRule};
use super::ModelError;
use serde::Serialize;

/// Below this |sin ϕ| (or |ϕ| for n = 1) a planar robot is taken to be in its plane;
/// far below what a user types or a camera measures, far above rounding of π.
const PLANE_TOLERANCE_RAD: f64 = 1e-6;
/// A one-tendon robot has one reachable length per θ (eq. 16); a length within this of
/// it is accepted (a user typing four decimals gets through, 0.004 N of axial force).
const SINGLE_TENDON_LENGTH_TOLERANCE_MM: f64 = 1e-3;

/// A constant-curvature configuration `q = (θ, ϕ, Lc)` in the base frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Configuration {
    /// Bending angle θ ≥ 0.
    pub theta_rad: f64,
    /// Bending-plane angle ϕ, from x towards y: the direction the tip bends to.
    pub phi_rad: f64,
    /// Centreline length Lc.
    pub length_mm: f64,
}

impl Configuration {
    pub fn from_degrees(theta_deg: f64, phi_deg: f64, length_mm: f64) -> Self {
        Configuration {
            theta_rad: theta_deg.to_radians(),
            phi_rad: phi_deg.to_radians(),
            length_mm,
        }
    }
    pub fn theta_deg(&self) -> f64 {
        self.theta_rad.to_degrees()
    }
    /// ϕ in degrees, wrapped to [0, 360).
    pub fn phi_deg(&self) -> f64 {
        self.phi_rad.to_degrees().rem_euclid(360.0)
    }
}

/// The load model of one robot, with its constants computed once (hot path of the
/// vision pipeline: one call per frame).
#[derive(Debug, Clone)]
pub struct LoadModel {
    robot: Robot,
    n: usize,
    /// E A (N).
    ea_n: f64,
    /// E I (N·mm²).
    ei_nmm2: f64,
    /// (k − 1) E I / (n L0 Ra), the bending coefficient of eq. 13 (N per rad).
    bend_n: f64,
    /// E A / (n L0), the axial coefficient (N per mm).
    axial_n_per_mm: f64,
    cos_beta: Vec<f64>,
    sin_beta: Vec<f64>,
}

/// Everything the CLI and `POST /api/v1/tensions` report for one configuration.
#[derive(Debug, Clone, Serialize)]
pub struct TensionReport {
    pub robot: String,
    pub tendons: usize,
    pub theta_deg: f64,
    pub phi_deg: f64,
    pub length_mm: f64,
    /// Pull-positive tension per tendon, tendon 1 first.
    pub tensions_n: Vec<f64>,
    /// `true` where the configuration would need the tendon to push.
    pub slack: Vec<bool>,
    pub any_slack: bool,
    /// No-slack length for this θ under the paper's worst-case rule.
    pub no_slack_worst_case_length_mm: f64,
    /// No-slack length for this θ and ϕ with the actual tendons.
    pub no_slack_exact_length_mm: f64,
    /// Tendon stretch δ_i (needs the robot's `tendon` block).
    pub stretch_mm: Option<Vec<f64>>,
    /// Length each actuator pulls in, L_ai (needs the `tendon` block).
    pub actuator_displacements_mm: Option<Vec<f64>>,
    pub jacobian: Jacobian,
}

/// ∂T_i/∂q for each tendon.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Jacobian {
    pub dtension_dtheta_n_per_rad: Vec<f64>,
    pub dtension_dphi_n_per_rad: Vec<f64>,
    pub dtension_dlength_n_per_mm: Vec<f64>,
}

impl LoadModel {
    pub fn new(robot: Robot) -> Self {
        let n = robot.tendons;
        let nf = n as f64;
        let ea_n = robot.axial_stiffness_n();
        let ei_nmm2 = robot.bending_stiffness_nmm2();
        let l0 = robot.length_mm;
        let ra = robot.tendon_offset_mm;
        let bend_n = (robot.k() - 1.0) * ei_nmm2 / (nf * l0 * ra);
        let axial_n_per_mm = ea_n / (nf * l0);
        let (sin_beta, cos_beta) = (0..n).map(|i| robot.tendon_angle_rad(i).sin_cos()).unzip();
        LoadModel {
            robot,
            n,
            ea_n,
            ei_nmm2,
            bend_n,
            axial_n_per_mm,
            cos_beta,
            sin_beta,
        }
    }

    pub fn robot(&self) -> &Robot {
        &self.robot
    }
    pub fn tendons(&self) -> usize {
        self.n
    }

    fn check_input(&self, q: &Configuration) -> Result<(), ModelError> {
        let invalid = |field, reason: String| Err(ModelError::InvalidInput { field, reason });
        if !q.theta_rad.is_finite() || q.theta_rad < 0.0 {
            return invalid("theta", format!("must be finite and ≥ 0 (bend towards ϕ + 180° instead of a negative θ), got {} rad", q.theta_rad));
        }
        // Beyond a full turn the section would pass through itself; such a number is
        // a unit slip (radians given as degrees, or garbage), named here rather than
        // blamed on a length computed from it.
        if q.theta_rad > std::f64::consts::TAU {
            return invalid(
                "theta",
                format!(
                    "must be at most 360°, got {:.4e}°",
                    q.theta_rad.to_degrees()
                ),
            );
        }
        if !q.phi_rad.is_finite() || q.phi_rad.abs() > 1e4 {
            return invalid(
                "phi",
                format!("must be finite and within ±1e4 rad, got {}", q.phi_rad),
            );
        }
        if !q.length_mm.is_finite() || q.length_mm <= 0.0 {
            return invalid(
                "length_mm",
                format!("must be positive, got {}", q.length_mm),
            );
        }
        Ok(())
    }

    /// Whether `q` can be held by this robot's tendons (always for n ≥ 3).
    pub fn check_reachable(&self, q: &Configuration) -> Result<(), ModelError> {
        self.check_input(q)?;
        match self.n {
            1 => {
                let wrapped = (q.phi_rad + std::f64::consts::PI)
                    .rem_euclid(2.0 * std::f64::consts::PI)
                    - std::f64::consts::PI;
                if q.theta_rad > 0.0 && wrapped.abs() > PLANE_TOLERANCE_RAD {
                    return Err(ModelError::Unreachable {
                        tendons: 1,
                        reason: format!(
                            "a single tendon bends only towards itself (ϕ = 0°), got ϕ = {:.4}°",
                            q.phi_deg()
                        ),
                    });
                }
                let need = self.single_tendon_length_mm(q.theta_rad);
                if (q.length_mm - need).abs() > SINGLE_TENDON_LENGTH_TOLERANCE_MM {
                    return Err(ModelError::Unreachable {
                        tendons: 1,
                        reason: format!(
                            "at θ = {:.4}° a single tendon holds only Lc = {need:.4} mm (eq. 16), got {:.4} mm",
                            q.theta_deg(),
                            q.length_mm
                        ),
                    });
                }
            }
            2 => {
                if q.theta_rad > 0.0 && q.phi_rad.sin().abs() > PLANE_TOLERANCE_RAD {
                    return Err(ModelError::Unreachable {
                        tendons: 2,
                        reason: format!(
                            "two opposite tendons bend only in their plane (ϕ = 0° or 180°), got ϕ = {:.4}°",
                            q.phi_deg()
                        ),
                    });
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// Eq. 16: the only length a one-tendon robot reaches at bending angle θ.
    pub(crate) fn single_tendon_length_mm(&self, theta_rad: f64) -> f64 {
        let r = &self.robot;
        r.length_mm - r.second_moment_mm4() * theta_rad / (r.area_mm2() * r.tendon_offset_mm)
    }

    /// Tensions (eq. 13) for a reachable configuration, tendon 1 first.
    pub fn tensions(&self, q: &Configuration) -> Result<Vec<f64>, ModelError> {
        let mut out = vec![0.0; self.n];
        self.tensions_into(q, &mut out)?;
        Ok(out)
    }

    /// Allocation-free form of [`tensions`](Self::tensions); `out` must hold `n` values.
    pub fn tensions_into(&self, q: &Configuration, out: &mut [f64]) -> Result<(), ModelError> {
        self.check_reachable(q)?;
        if out.len() != self.n {
            return Err(ModelError::InvalidInput {
                field: "tensions",
                reason: format!(
                    "output holds {} values, robot has {} tendons",
                    out.len(),
                    self.n
                ),
            });
        }
        let l0 = self.robot.length_mm;
        if self.n == 1 {
            // k − 1 = 0 in eq. 13: the single tendon's force is all axial, and eq. 16 ties
            // it to θ. Use the θ form so that the answer is exact at the accepted length.
            out[0] = self.ei_nmm2 * q.theta_rad / (l0 * self.robot.tendon_offset_mm);
            return Ok(());
        }
        let axial = self.axial_n_per_mm * (l0 - q.length_mm);
        let bend = self.bend_n * q.theta_rad;
        let (sp, cp) = q.phi_rad.sin_cos();
        for ((t, cb), sb) in out.iter_mut().zip(&self.cos_beta).zip(&self.sin_beta) {
            // cos(ϕ − β) without a trig call per tendon.
            let cos_alpha = cp * cb + sp * sb;
            *t = axial + bend * cos_alpha;
        }
        Ok(())
    }

    /// Forward statics, closed form: tensions → configuration. Any finite tensions are
    /// accepted (negative ones stand for the push a slack tendon cannot give).
    pub fn configuration(&self, tensions_n: &[f64]) -> Result<Configuration, ModelError> {
        if tensions_n.len() != self.n {
            return Err(ModelError::InvalidInput {
                field: "tensions_n",
                reason: format!("expected {} values, got {}", self.n, tensions_n.len()),
            });
        }
        if tensions_n.iter().any(|t| !t.is_finite()) {
            return Err(ModelError::InvalidInput {
                field: "tensions_n",
                reason: "all tensions must be finite".into(),
            });
        }
        let r = &self.robot;
        let (mut mx, mut my, mut sum) = (0.0, 0.0, 0.0);
        for ((t, cb), sb) in tensions_n.iter().zip(&self.cos_beta).zip(&self.sin_beta) {
            mx += t * cb;
            my += t * sb;
            sum += t;
        }
        mx *= r.tendon_offset_mm;
        my *= r.tendon_offset_mm;
        let m = mx.hypot(my);
        Ok(Configuration {
            theta_rad: r.length_mm * m / self.ei_nmm2,
            phi_rad: if m > 0.0 {
                my.atan2(mx).rem_euclid(2.0 * std::f64::consts::PI)
            } else {
                0.0
            },
            length_mm: r.length_mm - r.length_mm * sum / self.ea_n,
        })
    }

    /// ∂T/∂(θ, ϕ, Lc) (eq. 27), per tendon. Valid wherever the configuration is reachable.
    pub fn jacobian(&self, q: &Configuration) -> Jacobian {
        let (sp, cp) = q.phi_rad.sin_cos();
        let mut j = Jacobian {
            dtension_dtheta_n_per_rad: Vec::with_capacity(self.n),
            dtension_dphi_n_per_rad: Vec::with_capacity(self.n),
            dtension_dlength_n_per_mm: vec![-self.axial_n_per_mm; self.n],
        };
        for (cb, sb) in self.cos_beta.iter().zip(&self.sin_beta) {
            let cos_alpha = cp * cb + sp * sb;
            let sin_alpha = sp * cb - cp * sb;
            j.dtension_dtheta_n_per_rad.push(self.bend_n * cos_alpha);
            j.dtension_dphi_n_per_rad
                .push(-self.bend_n * q.theta_rad * sin_alpha);
        }
        if self.n == 1 {
            // On the reachable curve of eq. 16 the tension follows θ alone.
            j.dtension_dtheta_n_per_rad[0] =
                self.ei_nmm2 / (self.robot.length_mm * self.robot.tendon_offset_mm);
            j.dtension_dlength_n_per_mm[0] = 0.0;
        }
        j
    }

    /// Tendon stretch δ_i = T_i L_t0 / (E_t A_t) (eq. 6).
    pub fn stretch_mm(&self, tensions_n: &[f64]) -> Result<Vec<f64>, ModelError> {
        let t = self.robot.tendon.ok_or(ModelError::NoTendonMaterial {
            what: "tendon stretch",
        })?;
        let per_n = t.rest_length_mm / t.axial_stiffness_n();
        Ok(tensions_n.iter().map(|f| f * per_n).collect())
    }

    /// Actuator displacement L_ai = L0 − Lc + Ra θ cos α_i + δ_i (eq. 26): how far each
    /// motor must pull its tendon in from the rest pose.
    pub fn actuator_displacements_mm(&self, q: &Configuration) -> Result<Vec<f64>, ModelError> {
        let tensions = self.tensions(q)?;
        let stretch = self.stretch_mm(&tensions)?;
        let r = &self.robot;
        let (sp, cp) = q.phi_rad.sin_cos();
        Ok(self
            .cos_beta
            .iter()
            .zip(&self.sin_beta)
            .zip(&stretch)
            .map(|((cb, sb), d)| {
                r.length_mm - q.length_mm
                    + r.tendon_offset_mm * q.theta_rad * (cp * cb + sp * sb)
                    + d
            })
            .collect())
    }

    /// The no-slack length and tensions for this θ (and ϕ) under a slack-avoidance rule.
    pub fn no_slack(
        &self,
        theta_rad: f64,
        phi_rad: f64,
        rule: SlackRule,
    ) -> Result<NoSlack, ModelError> {
        super::slack::no_slack(self, theta_rad, phi_rad, rule)
    }

    pub(crate) fn cos_alpha_min(&self, phi_rad: f64) -> f64 {
        let (sp, cp) = phi_rad.sin_cos();
        self.cos_beta
            .iter()
            .zip(&self.sin_beta)
            .map(|(cb, sb)| cp * cb + sp * sb)
            .fold(f64::INFINITY, f64::min)
    }

    /// Everything reported for one configuration (CLI `tensions --json`, HTTP).
    pub fn report(&self, q: &Configuration) -> Result<TensionReport, ModelError> {
        let tensions_n = self.tensions(q)?;
        let slack: Vec<bool> = tensions_n.iter().map(|t| *t < 0.0).collect();
        let worst = self.no_slack(q.theta_rad, q.phi_rad, SlackRule::WorstCase)?;
        let exact = self.no_slack(q.theta_rad, q.phi_rad, SlackRule::Exact)?;
        let (stretch_mm, actuator_displacements_mm) = if self.robot.tendon.is_some() {
            (
                Some(self.stretch_mm(&tensions_n)?),
                Some(self.actuator_displacements_mm(q)?),
            )
        } else {
            (None, None)
        };
        Ok(TensionReport {
            robot: self.robot.name.clone(),
            tendons: self.n,
            theta_deg: q.theta_deg(),
            phi_deg: q.phi_deg(),
            length_mm: q.length_mm,
            any_slack: slack.iter().any(|s| *s),
            tensions_n,
            slack,
            no_slack_worst_case_length_mm: worst.length_mm,
            no_slack_exact_length_mm: exact.length_mm,
            stretch_mm,
            actuator_displacements_mm,
            jacobian: self.jacobian(q),
        })
    }

    pub(crate) fn ea_n(&self) -> f64 {
        self.ea_n
    }
}

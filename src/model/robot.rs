//! Robot parameters (`robot.yaml`), validated once so that the rest of the model can
//! trust them.

use super::limits::{Limits, LimitsFile};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::Path;

/// Errors while reading a robot file. Every message names the offending field.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("cannot read robot file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("robot file {path}: {message}")]
    Parse { path: String, message: String },
    #[error("robot file {path}: field `{field}` {reason}")]
    Invalid {
        path: String,
        field: &'static str,
        reason: String,
    },
    #[error("robot file {path}: field `{field}` {reason}")]
    InvalidLimit {
        path: String,
        field: String,
        reason: String,
    },
}

/// The file format of `robot.yaml` (INTERFACES.md); unknown fields are refused so a
/// typo never silently falls back to a default.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct RobotFile {
    name: String,
    tendons: i64,
    length_mm: f64,
    outer_radius_mm: f64,
    #[serde(default)]
    inner_radius_mm: f64,
    tendon_offset_mm: f64,
    youngs_modulus_mpa: f64,
    #[serde(default)]
    tendon: Option<TendonFile>,
    /// Safe loads, for the alarms; absent from files that set none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    limits: Option<LimitsFile>,
    /// A rigid cap or marker past the bending section, of another colour or
    /// brightness: its length.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    tip_cap_mm: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct TendonFile {
    youngs_modulus_gpa: f64,
    diameter_mm: f64,
    #[serde(default)]
    rest_length_mm: Option<f64>,
}

/// Tendon material, needed for stretch and actuator displacements.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TendonMaterial {
    pub youngs_modulus_gpa: f64,
    pub diameter_mm: f64,
    /// `L_t0`, the free length of tendon that stretches (defaults to the body's `L0`).
    pub rest_length_mm: f64,
}

impl TendonMaterial {
    /// Cross-section `A_t` in mm².
    pub fn area_mm2(&self) -> f64 {
        PI * self.diameter_mm * self.diameter_mm / 4.0
    }
    /// Axial stiffness `E_t A_t` in N.
    pub fn axial_stiffness_n(&self) -> f64 {
        self.youngs_modulus_gpa * 1e3 * self.area_mm2()
    }
}

/// A validated tendon-driven catheter: geometry, body modulus and (optionally) tendons.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Robot {
    pub name: String,
    /// `n`, the number of equidistant tendons (≥ 1).
    pub tendons: usize,
    /// `L0`, rest length of the bending section.
    pub length_mm: f64,
    pub outer_radius_mm: f64,
    pub inner_radius_mm: f64,
    /// `Ra`, radius at which the tendons run.
    pub tendon_offset_mm: f64,
    /// `E` of the body in MPa (= N/mm²).
    pub youngs_modulus_mpa: f64,
    pub tendon: Option<TendonMaterial>,
    /// Tension limits for the alarms (none unless the file sets them).
    pub limits: Limits,
    /// Length of a rigid tip cap or marker past the bending section (`tip_cap_mm`):
    /// the bending section's end is then its boundary with the cap, not a free end.
    pub tip_cap_mm: Option<f64>,
}

impl Robot {
    /// Reads and validates a `robot.yaml`.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, RobotError> {
        let path = path.as_ref();
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| RobotError::Io {
            path: shown.clone(),
            source,
        })?;
        Self::from_yaml_str(&text, &shown)
    }

    /// Parses and validates robot YAML; `origin` names the source in messages.
    pub fn from_yaml_str(text: &str, origin: &str) -> Result<Self, RobotError> {
        let file: RobotFile = serde_saphyr::from_str(text).map_err(|e| RobotError::Parse {
            path: origin.to_string(),
            message: e.to_string(),
        })?;
        Self::validate(file, origin)
    }

    /// The robot as `robot.yaml` text (the format it was read from).
    pub fn to_yaml_string(&self) -> String {
        let file = RobotFile {
            name: self.name.clone(),
            tendons: self.tendons as i64,
            length_mm: self.length_mm,
            outer_radius_mm: self.outer_radius_mm,
            inner_radius_mm: self.inner_radius_mm,
            tendon_offset_mm: self.tendon_offset_mm,
            youngs_modulus_mpa: self.youngs_modulus_mpa,
            tendon: self.tendon.map(|t| TendonFile {
                youngs_modulus_gpa: t.youngs_modulus_gpa,
                diameter_mm: t.diameter_mm,
                rest_length_mm: Some(t.rest_length_mm),
            }),
            limits: self.limits.to_file(),
            tip_cap_mm: self.tip_cap_mm,
        };
        serde_saphyr::to_string(&file).unwrap_or_default()
    }

    fn validate(f: RobotFile, origin: &str) -> Result<Self, RobotError> {
        let bad = |field: &'static str, reason: String| RobotError::Invalid {
            path: origin.to_string(),
            field,
            reason,
        };
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(field, format!("must be a positive number, got {v}")))
            }
        };
        if f.tendons < 1 {
            return Err(bad(
                "tendons",
                format!("must be at least 1, got {}", f.tendons),
            ));
        }
        if f.tendons > 64 {
            return Err(bad(
                "tendons",
                format!("must be at most 64, got {}", f.tendons),
            ));
        }
        positive("length_mm", f.length_mm)?;
        positive("outer_radius_mm", f.outer_radius_mm)?;
        if !(f.inner_radius_mm.is_finite() && f.inner_radius_mm >= 0.0) {
            return Err(bad(
                "inner_radius_mm",
                format!("must be ≥ 0, got {}", f.inner_radius_mm),
            ));
        }
        if f.inner_radius_mm >= f.outer_radius_mm {
            return Err(bad(
                "inner_radius_mm",
                format!(
                    "must be less than outer_radius_mm ({} ≥ {})",
                    f.inner_radius_mm, f.outer_radius_mm
                ),
            ));
        }
        positive("tendon_offset_mm", f.tendon_offset_mm)?;
        if f.tendon_offset_mm >= f.outer_radius_mm {
            return Err(bad(
                "tendon_offset_mm",
                format!(
                    "must be less than outer_radius_mm: tendons run inside the body ({} ≥ {})",
                    f.tendon_offset_mm, f.outer_radius_mm
                ),
            ));
        }
        positive("youngs_modulus_mpa", f.youngs_modulus_mpa)?;
        if let Some(c) = f.tip_cap_mm {
            positive("tip_cap_mm", c)?;
        }
        let tendon = match f.tendon {
            None => None,
            Some(t) => {
                positive("tendon.youngs_modulus_gpa", t.youngs_modulus_gpa)?;
                positive("tendon.diameter_mm", t.diameter_mm)?;
                let rest = t.rest_length_mm.unwrap_or(f.length_mm);
                positive("tendon.rest_length_mm", rest)?;
                Some(TendonMaterial {
                    youngs_modulus_gpa: t.youngs_modulus_gpa,
                    diameter_mm: t.diameter_mm,
                    rest_length_mm: rest,
                })
            }
        };
        let tendons = f.tendons as usize;
        let limits = match &f.limits {
            None => Limits::none(tendons),
            Some(l) => Limits::from_file(l, tendons).map_err(|e| RobotError::InvalidLimit {
                path: origin.to_string(),
                field: e.field,
                reason: e.reason,
            })?,
        };
        Ok(Robot {
            limits,
            name: f.name,
            tendons: f.tendons as usize,
            length_mm: f.length_mm,
            outer_radius_mm: f.outer_radius_mm,
            inner_radius_mm: f.inner_radius_mm,
            tendon_offset_mm: f.tendon_offset_mm,
            youngs_modulus_mpa: f.youngs_modulus_mpa,
            tendon,
            tip_cap_mm: f.tip_cap_mm,
        })
    }

    /// The paper's 4-tendon catheter (MODEL-NOTES.md), with the assumed 0.3 mm tendon.
    pub fn paper(tendons: usize) -> Self {
        Robot {
            name: format!("paper-{tendons}-tendon"),
            tendons,
            length_mm: 160.0,
            outer_radius_mm: 6.0,
            inner_radius_mm: 0.0,
            tendon_offset_mm: 3.5,
            youngs_modulus_mpa: 5.9,
            tendon: Some(TendonMaterial {
                youngs_modulus_gpa: 48.9,
                diameter_mm: 0.3,
                rest_length_mm: 160.0,
            }),
            limits: Limits::none(tendons),
            tip_cap_mm: None,
        }
    }

    /// Cross-section area `A` (mm²).
    pub fn area_mm2(&self) -> f64 {
        PI * (self.outer_radius_mm.powi(2) - self.inner_radius_mm.powi(2))
    }
    /// Second moment of area `I` (mm⁴).
    pub fn second_moment_mm4(&self) -> f64 {
        PI * (self.outer_radius_mm.powi(4) - self.inner_radius_mm.powi(4)) / 4.0
    }
    /// Axial stiffness `E A` (N).
    pub fn axial_stiffness_n(&self) -> f64 {
        self.youngs_modulus_mpa * self.area_mm2()
    }
    /// Bending stiffness `E I` (N·mm²).
    pub fn bending_stiffness_nmm2(&self) -> f64 {
        self.youngs_modulus_mpa * self.second_moment_mm4()
    }
    /// `k` of the paper: `n` for `n ≤ 2`, else 3.
    pub fn k(&self) -> f64 {
        if self.tendons <= 2 {
            self.tendons as f64
        } else {
            3.0
        }
    }
    /// Angle `β_i` of tendon `i` (0-based index) from the base x axis.
    pub fn tendon_angle_rad(&self, index: usize) -> f64 {
        2.0 * PI * index as f64 / self.tendons as f64
    }
}

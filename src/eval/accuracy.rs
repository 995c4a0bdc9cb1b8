//! Accuracy against ground truth, as the project's bars state it: the distributions
//! of the θ, ϕ, Lc and tension errors over the measured frames, the gross-error
//! rate (measured frames more than 1° or 1 mm off) and how often the reported SDs
//! cover the errors.

use crate::model::{Configuration, LoadModel};
use crate::pipeline::{Estimate, Status};
use serde::Serialize;

/// A measured frame is a gross error beyond this θ error (°) …
pub const GROSS_DEG: f64 = 1.0;
/// … or this Lc error (mm).
pub const GROSS_MM: f64 = 1.0;
/// ϕ is compared only where the bend is at least this large (°): below it the
/// bending plane is poorly defined by any measurement.
pub const PHI_FROM_THETA_DEG: f64 = 10.0;

/// What accuracy needs of one frame's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    pub ok: bool,
    pub theta_deg: Option<f64>,
    pub phi_deg: Option<f64>,
    pub length_mm: Option<f64>,
    pub tensions_n: Vec<f64>,
    pub theta_sd_deg: Option<f64>,
    pub length_sd_mm: Option<f64>,
}

impl From<&Estimate> for Measurement {
    fn from(e: &Estimate) -> Self {
        Measurement {
            ok: e.status == Status::Ok,
            theta_deg: e.theta_deg,
            phi_deg: e.phi_deg,
            length_mm: e.length_mm,
            tensions_n: e.tensions_n.clone().unwrap_or_default(),
            theta_sd_deg: e.theta_sd_deg,
            length_sd_mm: e.length_sd_mm,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("results CSV: {0}")]
    Csv(#[from] csv::Error),
    #[error("results CSV: no column `{0}`")]
    MissingColumn(&'static str),
}

/// Reads a results CSV as `process` writes it (INTERFACES.md), by column name.
pub fn read_results_csv(text: &str) -> Result<Vec<Measurement>, EvalError> {
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let header = r.headers()?.clone();
    let col = |name: &'static str| {
        header
            .iter()
            .position(|h| h == name)
            .ok_or(EvalError::MissingColumn(name))
    };
    let (status, theta, phi, length) = (
        col("status")?,
        col("theta_deg")?,
        col("phi_deg")?,
        col("length_mm")?,
    );
    let (theta_sd, length_sd) = (col("theta_sd_deg")?, col("length_sd_mm")?);
    let tension_cols: Vec<usize> = (1..)
        .map_while(|i| header.iter().position(|h| h == format!("tension_{i}_n")))
        .collect();
    let mut out = Vec::new();
    for rec in r.records() {
        let rec = rec?;
        let num = |i: usize| rec.get(i).and_then(|s| s.parse::<f64>().ok());
        out.push(Measurement {
            ok: rec.get(status) == Some("ok"),
            theta_deg: num(theta),
            phi_deg: num(phi),
            length_mm: num(length),
            tensions_n: tension_cols.iter().filter_map(|i| num(*i)).collect(),
            theta_sd_deg: num(theta_sd),
            length_sd_mm: num(length_sd),
        });
    }
    Ok(out)
}

/// Mean, median, 95th percentile and maximum of a set of absolute errors.
#[derive(Debug, Default, Clone, Copy, PartialEq, Serialize)]
pub struct Distribution {
    pub mean: f64,
    pub median: f64,
    pub p95: f64,
    pub max: f64,
}

impl Distribution {
    /// Of `v` (sorted in place); all 0 when empty.
    pub fn of(v: &mut [f64]) -> Distribution {
        if v.is_empty() {
            return Distribution::default();
        }
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        Distribution {
            mean: v.iter().sum::<f64>() / v.len() as f64,
            median: v[v.len() / 2],
            p95: at(0.95),
            max: v[v.len() - 1],
        }
    }
}

/// Errors of the measured frames against the truth.
#[derive(Debug, Default, Clone, Serialize)]
pub struct Accuracy {
    /// Measured (`ok`) frames with a truth to compare against.
    pub frames: usize,
    pub theta_deg: Distribution,
    /// Only where the true θ ≥ [`PHI_FROM_THETA_DEG`].
    pub phi_deg: Distribution,
    pub length_mm: Distribution,
    /// Every tendon of every frame, against the load model at the true shape.
    pub tension_n: Distribution,
    /// Frames more than [`GROSS_DEG`] or [`GROSS_MM`] off, and how many of those lie
    /// within 3 reported SDs in what is off.
    pub gross: usize,
    pub gross_covered_3sd: usize,
    /// Shares of the frames whose θ, and whose Lc, error lies within 2 reported SDs.
    pub theta_covered_2sd: f64,
    pub length_covered_2sd: f64,
}

impl Accuracy {
    /// Gross errors as a share of the measured frames.
    pub fn gross_rate(&self) -> f64 {
        self.gross as f64 / self.frames.max(1) as f64
    }
}

/// A frame `dtheta_deg` and `dlength_mm` off (absolute) is a gross error.
pub(crate) fn is_gross(dtheta_deg: f64, dlength_mm: f64) -> bool {
    dtheta_deg > GROSS_DEG || dlength_mm > GROSS_MM
}

/// The smallest angle between two directions (°).
fn angle_between_deg(a: f64, b: f64) -> f64 {
    ((a - b + 540.0).rem_euclid(360.0) - 180.0).abs()
}

/// Accuracy of `results` against `truth` (frame by frame; `None` truth: no
/// catheter, not compared).
pub fn accuracy(
    model: &LoadModel,
    truth: &[Option<Configuration>],
    results: &[Measurement],
) -> Accuracy {
    let (mut th, mut ph, mut lc, mut tn) = (vec![], vec![], vec![], vec![]);
    let (mut gross, mut gross_covered, mut th_in, mut lc_in) = (0, 0, 0, 0);
    for (t, m) in truth.iter().zip(results) {
        let (Some(t), true) = (t, m.ok) else {
            continue;
        };
        let (Some(et), Some(el)) = (m.theta_deg, m.length_mm) else {
            continue;
        };
        let (dth, dl) = ((et - t.theta_deg()).abs(), (el - t.length_mm).abs());
        th.push(dth);
        lc.push(dl);
        let sd = |v: Option<f64>| v.unwrap_or(0.0);
        th_in += usize::from(dth <= 2.0 * sd(m.theta_sd_deg));
        lc_in += usize::from(dl <= 2.0 * sd(m.length_sd_mm));
        if is_gross(dth, dl) {
            gross += 1;
            let covered = (dth <= GROSS_DEG || dth <= 3.0 * sd(m.theta_sd_deg))
                && (dl <= GROSS_MM || dl <= 3.0 * sd(m.length_sd_mm));
            gross_covered += usize::from(covered);
        }
        if t.theta_deg() >= PHI_FROM_THETA_DEG {
            if let Some(ep) = m.phi_deg {
                ph.push(angle_between_deg(ep, t.phi_deg()));
            }
        }
        if let Ok(tt) = model.tensions(t) {
            tn.extend(tt.iter().zip(&m.tensions_n).map(|(a, b)| (a - b).abs()));
        }
    }
    let n = th.len();
    Accuracy {
        frames: n,
        theta_deg: Distribution::of(&mut th),
        phi_deg: Distribution::of(&mut ph),
        length_mm: Distribution::of(&mut lc),
        tension_n: Distribution::of(&mut tn),
        gross,
        gross_covered_3sd: gross_covered,
        theta_covered_2sd: th_in as f64 / n.max(1) as f64,
        length_covered_2sd: lc_in as f64 / n.max(1) as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Robot;

    fn measured(th: f64, ph: f64, l: f64, sd: (f64, f64)) -> Measurement {
        Measurement {
            ok: true,
            theta_deg: Some(th),
            phi_deg: Some(ph),
            length_mm: Some(l),
            tensions_n: Vec::new(),
            theta_sd_deg: Some(sd.0),
            length_sd_mm: Some(sd.1),
        }
    }

    #[test]
    fn distributions_gross_errors_and_coverage() {
        let model = LoadModel::new(Robot::paper(4));
        let truth: Vec<Option<Configuration>> = vec![
            Some(Configuration::from_degrees(30.0, 359.0, 158.0)),
            Some(Configuration::from_degrees(30.0, 10.0, 158.0)),
            Some(Configuration::from_degrees(5.0, 10.0, 159.0)),
            None,
        ];
        let results = vec![
            // ϕ across 0°: 2° off, not 358°.
            measured(30.2, 1.0, 158.1, (0.2, 0.1)),
            // 3 mm off with an SD of 0.5: gross and not covered by 3 SDs.
            measured(30.0, 10.0, 161.0, (0.2, 0.5)),
            // 1.5° off with an SD of 0.6: gross, covered.
            measured(6.5, 90.0, 159.0, (0.6, 0.1)),
            measured(1.0, 0.0, 150.0, (0.1, 0.1)),
        ];
        let a = accuracy(&model, &truth, &results);
        assert_eq!(a.frames, 3);
        assert!((a.theta_deg.mean - (0.2 + 0.0 + 1.5) / 3.0).abs() < 1e-9);
        assert!((a.theta_deg.max - 1.5).abs() < 1e-9);
        // ϕ only where θ ≥ 10°: 2° and 0°.
        assert!((a.phi_deg.mean - 1.0).abs() < 1e-9, "{:?}", a.phi_deg);
        assert!((a.length_mm.max - 3.0).abs() < 1e-9);
        assert_eq!((a.gross, a.gross_covered_3sd), (2, 1));
        assert!((a.gross_rate() - 2.0 / 3.0).abs() < 1e-12);
        // θ within 2 SD: 0.2 ≤ 0.4, 0 ≤ 0.4, 1.5 > 1.2 → 2 of 3.
        assert!((a.theta_covered_2sd - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn the_results_csv_is_read_by_column_name() {
        let csv = "frame,time_s,status,theta_deg,phi_deg,length_mm,tension_1_n,tension_2_n,theta_sd_deg,length_sd_mm\n\
                   0,0.0,ok,30.5,12.0,158.2,1.5,2.5,0.3,0.2\n\
                   1,0.005,no_catheter,,,,,,,\n";
        let m = read_results_csv(csv).unwrap();
        assert_eq!(m.len(), 2);
        assert!(m[0].ok && !m[1].ok);
        assert_eq!(m[0].tensions_n, vec![1.5, 2.5]);
        assert_eq!(m[0].length_sd_mm, Some(0.2));
        assert_eq!(m[1].theta_deg, None);
        let bad = read_results_csv("frame,status\n0,ok\n")
            .unwrap_err()
            .to_string();
        assert!(bad.contains("theta_deg"), "{bad}");
    }

    #[test]
    fn percentiles_of_a_known_set() {
        let mut v: Vec<f64> = (1..=100).map(f64::from).collect();
        let d = Distribution::of(&mut v);
        assert_eq!((d.mean, d.median, d.max), (50.5, 51.0, 100.0));
        assert_eq!(d.p95, 95.0);
    }
}

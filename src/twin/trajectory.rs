//! Configurations to render: smooth trajectories and the paper's experiment grid.
//! Lengths follow the no-slack controller (the paper's worst-case rule), as on the
//! paper's robot.

use crate::model::{Configuration, LoadModel, ModelError, SlackRule};

/// A timed frame: `None` is a frame with no catheter in view.
pub type Frame = (f64, Option<Configuration>);

fn at_no_slack(
    model: &LoadModel,
    theta_deg: f64,
    phi_deg: f64,
) -> Result<Configuration, ModelError> {
    let theta = theta_deg.to_radians();
    let phi = phi_deg.to_radians();
    Ok(model
        .no_slack(theta, phi, SlackRule::WorstCase)?
        .configuration)
}

/// A smooth sweep: θ rises from 0 to `theta_max_deg` and back (raised cosine) while ϕ
/// turns once through 360°, sampled at `rate_hz` for `duration_s`.
pub fn sweep(
    model: &LoadModel,
    duration_s: f64,
    rate_hz: f64,
    theta_max_deg: f64,
) -> Result<Vec<Frame>, ModelError> {
    let n = (duration_s * rate_hz).round().max(1.0) as usize;
    (0..n)
        .map(|i| {
            let t = i as f64 / rate_hz;
            let u = t / duration_s;
            let theta = theta_max_deg * 0.5 * (1.0 - (std::f64::consts::TAU * u).cos());
            let phi = (360.0 * u + 15.0) % 360.0;
            at_no_slack(model, theta, phi).map(|q| (t, Some(q)))
        })
        .collect()
}

/// The paper's grid: straight home pose, then θ ∈ {10, 30, 50}° × ϕ ∈ {0, 45, …, 315}°,
/// each at the no-slack length; one frame per configuration at `rate_hz`.
pub fn paper_grid(model: &LoadModel, rate_hz: f64) -> Result<Vec<Frame>, ModelError> {
    let mut qs = vec![at_no_slack(model, 0.0, 0.0)?];
    for theta in [10.0, 30.0, 50.0] {
        for k in 0..8 {
            qs.push(at_no_slack(model, theta, 45.0 * k as f64)?);
        }
    }
    Ok(qs
        .into_iter()
        .enumerate()
        .map(|(i, q)| (i as f64 / rate_hz, Some(q)))
        .collect())
}

/// Parses `theta_deg,phi_deg,length_mm` rows (header optional; an empty length means
/// the no-slack length; the word `none` means a frame without catheter).
pub fn from_csv(model: &LoadModel, text: &str, rate_hz: f64) -> Result<Vec<Frame>, String> {
    let mut out = Vec::new();
    for (lineno, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with("theta") {
            continue;
        }
        let t = out.len() as f64 / rate_hz;
        if line.eq_ignore_ascii_case("none") {
            out.push((t, None));
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |i: usize, name: &str| -> Result<f64, String> {
            f.get(i)
                .ok_or_else(|| format!("line {}: missing {name}", lineno + 1))?
                .parse::<f64>()
                .map_err(|e| format!("line {}: {name}: {e}", lineno + 1))
        };
        let (theta, phi) = (num(0, "theta_deg")?, num(1, "phi_deg")?);
        let q = match f.get(2).filter(|s| !s.is_empty()) {
            Some(_) => Configuration::from_degrees(theta, phi, num(2, "length_mm")?),
            None => {
                at_no_slack(model, theta, phi).map_err(|e| format!("line {}: {e}", lineno + 1))?
            }
        };
        out.push((t, Some(q)));
    }
    Ok(out)
}

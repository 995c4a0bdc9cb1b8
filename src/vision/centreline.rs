//! An ordered, sub-pixel centreline of a tube in one image, traced from the projected
//! base point: perpendicular intensity profiles, edges at the gradient extrema
//! (sub-pixel, parabolic), centre = midpoint of the two edges — so that a one-sided
//! light shifts neither the centre nor the width the way a threshold would. The tip
//! is found as its own edge along the axis (the end face), not as a skeleton end.

use nalgebra::Vector2;

/// Profile sample spacing (px).
const PROFILE_STEP_PX: f64 = 0.5;
/// Parallel profile lines averaged per station, offsets along the axis (px).
const PROFILE_LINES: [f64; 4] = [-1.5, -0.5, 0.5, 1.5];
/// An edge needs at least this gradient (grey levels per px after smoothing): well
/// above sensor noise (σ ≈ 2 gives ≈ 0.7 here), well below a real tube edge (≥ 20).
pub const MIN_EDGE_GRADIENT: f64 = 5.0;
/// Accepted width relative to the running width: a tube changes width slowly.
const WIDTH_RANGE: (f64, f64) = (0.6, 1.5);

/// Which way the catheter differs from its background.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Polarity {
    #[default]
    Bright,
    Dark,
}

/// A grey image borrowed as bytes (row-major, `w × h`).
pub struct GreyView<'a> {
    pub data: &'a [u8],
    pub w: usize,
    pub h: usize,
    pub polarity: Polarity,
}

impl GreyView<'_> {
    fn sample(&self, p: Vector2<f64>) -> Option<f64> {
        if !(p.x >= 0.0 && p.y >= 0.0 && p.x < (self.w - 1) as f64 && p.y < (self.h - 1) as f64) {
            return None;
        }
        let (x, y) = (p.x as usize, p.y as usize);
        let (a, b) = (p.x - x as f64, p.y - y as f64);
        let i = y * self.w + x;
        let g = |k: usize| self.data[k] as f64;
        let v = g(i) * (1.0 - a) * (1.0 - b)
            + g(i + 1) * a * (1.0 - b)
            + g(i + self.w) * (1.0 - a) * b
            + g(i + self.w + 1) * a * b;
        Some(if self.polarity == Polarity::Dark {
            255.0 - v
        } else {
            v
        })
    }

    /// Averaged, smoothed profile across `dir_across` at `centre`, from −half to +half.
    fn profile(
        &self,
        centre: Vector2<f64>,
        along: Vector2<f64>,
        across: Vector2<f64>,
        half: f64,
    ) -> Option<Vec<f64>> {
        let n = (2.0 * half / PROFILE_STEP_PX).round() as usize + 1;
        let mut out = Vec::with_capacity(n);
        for k in 0..n {
            let t = -half + k as f64 * PROFILE_STEP_PX;
            let mut acc = 0.0;
            for o in PROFILE_LINES {
                acc += self.sample(centre + across * t + along * o)?;
            }
            out.push(acc / PROFILE_LINES.len() as f64);
        }
        Some(smooth(&out))
    }
}

/// [1 4 6 4 1]/16 binomial smoothing (σ ≈ 1 sample = 0.5 px).
fn smooth(v: &[f64]) -> Vec<f64> {
    let n = v.len();
    (0..n)
        .map(|i| {
            let g = |d: isize| v[(i as isize + d).clamp(0, n as isize - 1) as usize];
            (g(-2) + 4.0 * g(-1) + 6.0 * g(0) + 4.0 * g(1) + g(2)) / 16.0
        })
        .collect()
}

/// Index of the extreme of the derivative in `lo..hi`, refined by a parabola; returns
/// (position in samples, derivative per px).
fn extreme(d: &[f64], lo: usize, hi: usize, maximum: bool) -> Option<(f64, f64)> {
    if hi <= lo + 2 || hi > d.len() {
        return None;
    }
    let sign = if maximum { 1.0 } else { -1.0 };
    let (mut bi, mut bv) = (lo, f64::MIN);
    for (i, v) in d.iter().enumerate().take(hi).skip(lo) {
        if sign * v > bv {
            bv = sign * v;
            bi = i;
        }
    }
    if bi == 0 || bi + 1 >= d.len() {
        return Some((bi as f64, bv / PROFILE_STEP_PX));
    }
    let (a, b, c) = (sign * d[bi - 1], bv, sign * d[bi + 1]);
    let den = a - 2.0 * b + c;
    let off = if den.abs() > 1e-12 {
        (0.5 * (a - c) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    Some((bi as f64 + off, bv / PROFILE_STEP_PX))
}

/// Among local extrema of `d` (maxima, or minima when `!maximum`) at least
/// [`MIN_EDGE_GRADIENT`] strong and at least a quarter of the strongest, the one
/// nearest to sample position `predicted`, refined by a parabola.
fn nearest_extremum(d: &[f64], predicted: f64, maximum: bool) -> Option<(f64, f64)> {
    let sign = if maximum { 1.0 } else { -1.0 };
    let n = d.len();
    if n < 5 {
        return None;
    }
    let strongest = d.iter().map(|v| sign * v).fold(f64::MIN, f64::max) / PROFILE_STEP_PX;
    let thr = MIN_EDGE_GRADIENT.max(0.25 * strongest) * PROFILE_STEP_PX;
    let mut best: Option<(f64, f64)> = None;
    for i in 1..n - 1 {
        let v = sign * d[i];
        if v >= thr && v >= sign * d[i - 1] && v > sign * d[i + 1] {
            let (a, c) = (sign * d[i - 1], sign * d[i + 1]);
            let den = a - 2.0 * v + c;
            let off = if den.abs() > 1e-12 {
                (0.5 * (a - c) / den).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            let pos = i as f64 + off;
            if best.is_none_or(|b| (pos - predicted).abs() < (b.0 - predicted).abs()) {
                best = Some((pos, v / PROFILE_STEP_PX));
            }
        }
    }
    best
}

/// Sub-pixel correction of an edge at sample `e` (outward direction `out` = ±1 in
/// samples): with the step height and the inside slope measured beside it and the
/// blur estimated from the peak gradient, the peak of (blurred step + ramp) lies
/// `ramp σ² / step` inside the true edge.
fn correct_edge(p: &[f64], e: f64, out: f64) -> f64 {
    let at = |x: f64| -> Option<f64> {
        if x < 0.0 || x > (p.len() - 1) as f64 {
            return None;
        }
        let i = (x.floor() as usize).min(p.len() - 2);
        let f = x - i as f64;
        Some(p[i] * (1.0 - f) + p[i + 1] * f)
    };
    let px = 1.0 / PROFILE_STEP_PX; // samples per px
    let (Some(o), Some(i2), Some(i4), Some(g1), Some(g0)) = (
        at(e + out * 3.0 * px),
        at(e - out * 2.0 * px),
        at(e - out * 4.0 * px),
        at(e + out * 0.25 * px),
        at(e - out * 0.25 * px),
    ) else {
        return e;
    };
    // Inside slope towards the edge (grey/px, positive when brighter inwards).
    let ramp = (i4 - i2) / 2.0 * -1.0;
    let step = (i2 + ramp * 2.0) - o;
    let peak = (g0 - g1).abs() / 0.5;
    if !(step > 1.0) || !(peak > 0.0) {
        return e;
    }
    let sigma = (step
        / ((peak - ramp.abs() / 2.0).max(1e-6) * (2.0 * std::f64::consts::PI).sqrt()))
    .clamp(0.3, 3.0);
    // A ramp rising inwards (ramp < 0 here means brighter inside) pulls the peak inwards.
    let shift_px = (-ramp * sigma * sigma / step).clamp(-1.0, 1.0);
    e + out * shift_px * px
}

fn derivative(p: &[f64]) -> Vec<f64> {
    let n = p.len();
    (0..n)
        .map(|i| {
            if i == 0 || i + 1 == n {
                0.0
            } else {
                (p[i + 1] - p[i - 1]) / 2.0
            }
        })
        .collect()
}

#[derive(Debug, Clone)]
pub struct Centreline {
    /// Centre points from base to tip (px, distorted image coordinates).
    pub points: Vec<Vector2<f64>>,
    pub widths_px: Vec<f64>,
    /// The end-face edge on the axis, if seen.
    pub tip: Option<Vector2<f64>>,
    /// Axis direction at the tip (unit, px).
    pub tip_dir: Vector2<f64>,
    /// The trace ran into the image border before the tip.
    pub left_image: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TraceFailure {
    /// No tube edges where the catheter leaves its mount.
    NoCatheter,
    /// The start point is outside the image.
    BaseNotInView,
}

/// Traces from `start` (just below the base, px) along `dir` (unit) with the
/// expected tube width `width_px`; `step_px` between stations.
pub fn trace(
    img: &GreyView,
    start: Vector2<f64>,
    dir: Vector2<f64>,
    width_px: f64,
    step_px: f64,
    max_stations: usize,
) -> Result<Centreline, TraceFailure> {
    if img.sample(start).is_none() {
        return Err(TraceFailure::BaseNotInView);
    }
    let mut points: Vec<Vector2<f64>> = Vec::new();
    let mut widths: Vec<f64> = Vec::new();
    let mut width = width_px;
    let mut along = dir.normalize();
    let mut pos = start;
    let mut left_image = false;
    let mut misses = 0;
    for _ in 0..max_stations {
        let across = Vector2::new(-along.y, along.x);
        let half = width * 1.1;
        let Some(prof) = img.profile(pos, along, across, half) else {
            left_image = true;
            break;
        };
        let d = derivative(&prof);
        let mid = (prof.len() / 2) as f64;
        let half_w = width / 2.0 / PROFILE_STEP_PX;
        // Rising edge before the centre, falling edge after it (bright tube): the
        // significant local extremum nearest to where the edge is predicted, so that
        // a shading ramp inside a side-lit tube is not taken for its edge.
        let found =
            nearest_extremum(&d, mid - half_w, true).zip(nearest_extremum(&d, mid + half_w, false));
        // Side light: a shading ramp inside the edge pulls the gradient peak inwards by
        // ramp·σ²/step (step blurred by σ plus a ramp); measure and undo it.
        let found = found.map(|((a, ga), (b, gb))| {
            (
                (correct_edge(&prof, a, -1.0), ga),
                (correct_edge(&prof, b, 1.0), gb),
            )
        });
        let ok = found.and_then(|((a, ga), (b, gb))| {
            let w = (b - a) * PROFILE_STEP_PX;
            let good = ga >= MIN_EDGE_GRADIENT
                && gb >= MIN_EDGE_GRADIENT
                && w >= WIDTH_RANGE.0 * width
                && w <= WIDTH_RANGE.1 * width;
            good.then_some((a, b, w))
        });
        match ok {
            Some((a, b, w)) => {
                misses = 0;
                let c = -half + (a + b) / 2.0 * PROFILE_STEP_PX;
                let centre = pos + across * c;
                points.push(centre);
                widths.push(w);
                width = 0.8 * width + 0.2 * w;
                if points.len() >= 4 {
                    let k = points.len();
                    let back = points[k - 4];
                    let nd = (centre - back).normalize();
                    if nd.iter().all(|v| v.is_finite()) {
                        along = nd;
                    }
                }
                pos = centre + along * step_px;
            }
            None => {
                misses += 1;
                // Allow a few stations for the mount's face below the base, and for a
                // highlight or a crossing clutter edge along the body.
                if misses <= 2 {
                    pos += along * step_px;
                    continue;
                }
                break;
            }
        }
    }
    if points.len() < 3 {
        return Err(TraceFailure::NoCatheter);
    }
    let last = points[points.len() - 1];
    // The end face: the strongest falling edge along the axis beyond the last centre.
    let mut tip = None;
    if !left_image {
        let reach = width * 1.5 + step_px;
        let back = width * 0.8;
        let n = ((reach + back) / PROFILE_STEP_PX) as usize + 1;
        let across = Vector2::new(-along.y, along.x);
        let mut prof = Vec::with_capacity(n);
        let mut inside = true;
        for k in 0..n {
            let t = -back + k as f64 * PROFILE_STEP_PX;
            let mut acc = 0.0;
            for o in [-0.25, 0.0, 0.25] {
                match img.sample(last + along * t + across * (o * width)) {
                    Some(v) => acc += v,
                    None => inside = false,
                }
            }
            prof.push(acc / 3.0);
        }
        if inside {
            let prof = smooth(&prof);
            let d = derivative(&prof);
            if let Some((i, g)) = extreme(&d, 1, d.len() - 1, false) {
                if g >= MIN_EDGE_GRADIENT {
                    tip = Some(last + along * (-back + i * PROFILE_STEP_PX));
                }
            }
        } else {
            left_image = true;
        }
    }
    Ok(Centreline {
        points,
        widths_px: widths,
        tip,
        tip_dir: along,
        left_image,
    })
}

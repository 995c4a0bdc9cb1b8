//! One tube edge in a profile across the axis: the significant gradient extremum
//! nearest its predicted place, moved out to the outline (the outermost extremum of
//! its rise) and corrected for the shading ramp behind it.

use super::profile::{parabola_offset, PROFILE_STEP_PX};

/// An edge needs at most this gradient (grey levels per px after smoothing) to
/// count: well above sensor noise (σ ≈ 2 gives ≈ 0.7 here), well below a real tube
/// edge (≥ 20). An image whose noise is lower lowers it
/// ([`super::noise::min_edge_gradient`]).
pub const MIN_EDGE_GRADIENT: f64 = 5.0;

/// The walk from a gradient peak outwards to the outline ([`outermost_of_rise`])
/// goes on while the gradient stays above this fraction of the peak's, and stops at
/// extrema at least `OUTER_MIN_FRACTION` as strong (weaker ones are noise or texture
/// on a dim limb; 0.5 let a weak limb's edge wander by 2 px between stations).
const OUTER_WALK_FRACTION: f64 = 0.3;
const OUTER_MIN_FRACTION: f64 = 0.7;
/// Blur of a profile's edges (px) for [`shading_corrected`]: the profile's own
/// smoothing (bilinear sampling, 3-line mean, binomial filter, central difference:
/// ≈ 0.76 px) with a typical 0.6–0.7 px optical blur.
pub(crate) const SHADING_SIGMA_PX: f64 = 1.0;
/// Where the ramp slope is read (σ inside the peak), and its bound (fraction of
/// the peak's gradient: beyond it the profile is no step-and-ramp).
const SHADING_PROBE_SIGMAS: f64 = 2.5;
const SHADING_MAX_RAMP: f64 = 0.8;

/// A tube edge in a profile's derivative `d` near sample position `predicted`
/// (rising edge for `maximum`, falling otherwise): (position in samples, gradient
/// per px). Three steps, each against a way a gradient peak misses the outline:
/// the significant extremum nearest the prediction (not clutter further out), then
/// the outermost extremum of the rise it belongs to (a shading ramp inside a
/// side-lit tube peaks inside its dim limb), then [`shading_corrected`].
pub(crate) fn tube_edge(
    d: &[f64],
    predicted: f64,
    reach: f64,
    maximum: bool,
    min_gradient: f64,
) -> Option<(f64, f64)> {
    let thr = edge_threshold(d, if maximum { 1.0 } else { -1.0 }, min_gradient);
    tube_edge_above(d, predicted, reach, maximum, thr, min_gradient)
}

/// [`tube_edge`] with the significance threshold `thr` (derivative per sample)
/// given: where an edge is expected at a known place, any extremum clear of noise
/// counts, however much stronger the profile's other edge. `min_gradient` (grey/px)
/// is the image's edge threshold, which bounds the walk to the outline.
pub(crate) fn tube_edge_above(
    d: &[f64],
    predicted: f64,
    reach: f64,
    maximum: bool,
    thr: f64,
    min_gradient: f64,
) -> Option<(f64, f64)> {
    let (i, g) = nearest_extremum(d, predicted, maximum, thr)?;
    let limit = if maximum {
        predicted - reach
    } else {
        predicted + reach
    };
    let (pos, g) = outermost_of_rise(d, i, g, maximum, limit, thr, min_gradient);
    let sigma = SHADING_SIGMA_PX / PROFILE_STEP_PX;
    Some((
        shading_corrected(d, pos, g * PROFILE_STEP_PX, maximum, sigma),
        g,
    ))
}

/// Among local extrema of `d` (maxima, or minima when `!maximum`) at least
/// `thr` ([`edge_threshold`]) strong, the one nearest to sample position
/// `predicted`: (its sample index, gradient per px).
fn nearest_extremum(d: &[f64], predicted: f64, maximum: bool, thr: f64) -> Option<(usize, f64)> {
    let sign = if maximum { 1.0 } else { -1.0 };
    let n = d.len();
    if n < 5 {
        return None;
    }
    let mut best: Option<(usize, f64, f64)> = None;
    for i in 1..n - 1 {
        let v = sign * d[i];
        if v >= thr && v >= sign * d[i - 1] && v > sign * d[i + 1] {
            let pos = i as f64 + parabola_offset(sign * d[i - 1], v, sign * d[i + 1]);
            if best.is_none_or(|b| (pos - predicted).abs() < (b.1 - predicted).abs()) {
                best = Some((i, pos, v / PROFILE_STEP_PX));
            }
        }
    }
    best.map(|(i, _, g)| (i, g))
}

/// Smallest derivative (per sample) that counts as an edge in `d`: at least the
/// image's `min_gradient` (grey/px) and a quarter of the strongest.
fn edge_threshold(d: &[f64], sign: f64, min_gradient: f64) -> f64 {
    let strongest = d.iter().map(|v| sign * v).fold(f64::MIN, f64::max) / PROFILE_STEP_PX;
    min_gradient.max(0.25 * strongest) * PROFILE_STEP_PX
}

/// From the extremum at index `i` (gradient `g` per px) outwards while the gradient
/// stays above [`OUTER_WALK_FRACTION`] of it, no further than sample `limit` (clutter
/// as bright as the tube touching it continues the rise beyond): the outermost local
/// extremum passed that is at least [`OUTER_MIN_FRACTION`] as strong. Where the light
/// leaves a limb dim, the step onto the tube is small and the ramp behind it steep;
/// the outline is the step. Returns (sub-pixel position in samples, gradient per px).
fn outermost_of_rise(
    d: &[f64],
    i: usize,
    g: f64,
    maximum: bool,
    limit: f64,
    thr: f64,
    min_gradient: f64,
) -> (f64, f64) {
    let sign = if maximum { 1.0 } else { -1.0 };
    let n = d.len();
    let keep = (OUTER_WALK_FRACTION * g).max(0.5 * min_gradient) * PROFILE_STEP_PX;
    let strong = thr.max(OUTER_MIN_FRACTION * g * PROFILE_STEP_PX);
    let peak_at =
        |k: usize| k as f64 + parabola_offset(sign * d[k - 1], sign * d[k], sign * d[k + 1]);
    let mut out = (peak_at(i), g);
    let mut k = i;
    loop {
        // Outwards: towards lower indices for a rising edge.
        k = match maximum {
            true if k > 1 => k - 1,
            false if k + 2 < n => k + 1,
            _ => break,
        };
        let v = sign * d[k];
        if v < keep || (maximum && (k as f64) < limit) || (!maximum && (k as f64) > limit) {
            break;
        }
        if v >= strong && v >= sign * d[k - 1] && v >= sign * d[k + 1] {
            out = (peak_at(k), v / PROFILE_STEP_PX);
        }
    }
    out
}

/// Linear interpolation of `d` at sample position `x` (clamped to the ends).
fn at(d: &[f64], x: f64) -> f64 {
    let x = x.clamp(0.0, (d.len() - 1) as f64);
    let i = (x as usize).min(d.len().saturating_sub(2));
    let f = x - i as f64;
    d[i] * (1.0 - f) + d[(i + 1).min(d.len() - 1)] * f
}

/// First-order correction of a gradient-peak edge for the shading inside it: a step
/// of height `a` followed by a ramp of slope `b`, blurred by σ, has its gradient
/// peak `b σ² / a` inside the step (outside, for a ramp falling inwards, as under a
/// bright rim). `b` is read [`SHADING_PROBE_SIGMAS`] σ inside the peak, `a` follows
/// from the peak's height (`a / (σ √2π) + b / 2`). Positions, σ and the derivative
/// in samples.
pub(crate) fn shading_corrected(d: &[f64], pos: f64, peak: f64, maximum: bool, sigma: f64) -> f64 {
    // Rising edge (maximum): the tube lies towards higher indices.
    let inward = if maximum { 1.0 } else { -1.0 };
    let b = (inward * at(d, pos + inward * SHADING_PROBE_SIGMAS * sigma))
        .clamp(-SHADING_MAX_RAMP * peak, SHADING_MAX_RAMP * peak);
    let step = (peak - 0.5 * b) * sigma * (2.0 * std::f64::consts::PI).sqrt();
    if step <= 0.0 {
        return pos;
    }
    pos - inward * (b * sigma * sigma / step).clamp(-sigma, sigma)
}

//! An ordered, sub-pixel centreline of a tube in one image, traced from the projected
//! base point: perpendicular intensity profiles, edges at the gradient extrema
//! (sub-pixel, parabolic) moved to the outline — the outermost extremum of a rise
//! (a dim limb) and corrected for the shading ramp behind it ([`tube_edge`]) —,
//! centre = midpoint of the two edges, so that a one-sided light shifts neither the
//! centre nor the width the way a threshold would. The tip is found as its own edge
//! along the axis (the end face), not as a skeleton end.

use nalgebra::Vector2;

/// Profile sample spacing (px).
const PROFILE_STEP_PX: f64 = 0.5;
/// Parallel profile lines averaged per station, offsets along the axis (px).
const PROFILE_LINES: [f64; 3] = [-1.0, 0.0, 1.0];
/// An edge needs at least this gradient (grey levels per px after smoothing): well
/// above sensor noise (σ ≈ 2 gives ≈ 0.7 here), well below a real tube edge (≥ 20).
pub const MIN_EDGE_GRADIENT: f64 = 5.0;
/// A pair is lopsided when its weaker edge has less than this fraction of the
/// stronger's gradient and lies more than this fraction of the width (and twice as
/// far as the stronger) off its predicted place: the stronger edge then places the
/// station alone.
const LOPSIDED_GRADIENT: f64 = 0.35;
const LOPSIDED_OFFSET: f64 = 0.1;
/// One-edge stations: at most this many in a row, the edge within this fraction of
/// the width of where it is predicted.
const MAX_SINGLE_RUN: usize = 100;
const SINGLE_EDGE_TOL_WIDTHS: f64 = 0.15;
/// Each edge of a pair within this fraction of the width of its predicted place.
const PAIR_EDGE_TOL_WIDTHS: f64 = 0.22;
/// Accepted width relative to the running width: a tube changes width slowly.
const WIDTH_RANGE: (f64, f64) = (0.6, 1.5);
/// Largest change of the running width per station (fraction).
const WIDTH_DRIFT: f64 = 0.01;
/// The walk from a gradient peak outwards to the outline ([`outermost_of_rise`])
/// goes on while the gradient stays above this fraction of the peak's, and stops at
/// extrema at least `OUTER_MIN_FRACTION` as strong (weaker ones are noise or texture
/// on a dim limb; 0.5 let a weak limb's edge wander by 2 px between stations).
const OUTER_WALK_FRACTION: f64 = 0.3;
const OUTER_MIN_FRACTION: f64 = 0.7;
/// The walk ends this far (tube widths) outside the edge's predicted place.
const OUTER_REACH_WIDTHS: f64 = 0.1;
/// Blur of a profile's edges (px) for [`shading_corrected`]: the profile's own
/// smoothing (bilinear sampling, 3-line mean, binomial filter, central difference:
/// ≈ 0.76 px) with a typical 0.6–0.7 px optical blur.
const SHADING_SIGMA_PX: f64 = 1.0;
/// Where the ramp slope is read (σ inside the peak), and its bound (fraction of
/// the peak's gradient: beyond it the profile is no step-and-ramp).
const SHADING_PROBE_SIGMAS: f64 = 2.5;
const SHADING_MAX_RAMP: f64 = 0.8;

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
    let off = parabola_offset(sign * d[bi - 1], bv, sign * d[bi + 1]);
    Some((bi as f64 + off, bv / PROFILE_STEP_PX))
}

/// Sub-pixel offset (−0.5…0.5 samples) of the peak of `a, b, c` by a parabola.
fn parabola_offset(a: f64, b: f64, c: f64) -> f64 {
    let den = a - 2.0 * b + c;
    if den.abs() > 1e-12 {
        (0.5 * (a - c) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// A tube edge in a profile's derivative `d` near sample position `predicted`
/// (rising edge for `maximum`, falling otherwise): (position in samples, gradient
/// per px). Three steps, each against a way a gradient peak misses the outline:
/// the significant extremum nearest the prediction (not clutter further out), then
/// the outermost extremum of the rise it belongs to (a shading ramp inside a
/// side-lit tube peaks inside its dim limb), then [`shading_corrected`].
fn tube_edge(d: &[f64], predicted: f64, reach: f64, maximum: bool) -> Option<(f64, f64)> {
    let thr = edge_threshold(d, if maximum { 1.0 } else { -1.0 });
    let (i, g) = nearest_extremum(d, predicted, maximum, thr)?;
    let limit = if maximum {
        predicted - reach
    } else {
        predicted + reach
    };
    let (pos, g) = outermost_of_rise(d, i, g, maximum, limit, thr);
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

/// Smallest derivative (per sample) that counts as an edge in `d`: at least
/// [`MIN_EDGE_GRADIENT`] and a quarter of the strongest.
fn edge_threshold(d: &[f64], sign: f64) -> f64 {
    let strongest = d.iter().map(|v| sign * v).fold(f64::MIN, f64::max) / PROFILE_STEP_PX;
    MIN_EDGE_GRADIENT.max(0.25 * strongest) * PROFILE_STEP_PX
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
) -> (f64, f64) {
    let sign = if maximum { 1.0 } else { -1.0 };
    let n = d.len();
    let keep = (OUTER_WALK_FRACTION * g).max(0.5 * MIN_EDGE_GRADIENT) * PROFILE_STEP_PX;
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
fn shading_corrected(d: &[f64], pos: f64, peak: f64, maximum: bool, sigma: f64) -> f64 {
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

/// How far beyond the last centre the end face is searched (tube widths): a face
/// seen face-on extends about one width beyond the body's end.
const TIP_REACH_WIDTHS: f64 = 2.2;
/// The end edge is where the axis profile returns to within this fraction of the
/// tube–background contrast of the background (low enough that a dim end face seen
/// face-on still counts as tube).
const TIP_BACKGROUND_FRACTION: f64 = 0.04;
/// The end edge found there needs only this gradient (grey/px): that an edge is
/// there is already known; a dim end face against the background is a weak one.
const TIP_MIN_GRADIENT: f64 = 1.5;
/// ... but never less than this many grey levels (well above smoothed noise).
const TIP_BACKGROUND_GREY: f64 = 5.0;
/// Background must continue this far (px) beyond the end.
const TIP_BACKGROUND_RUN_PX: f64 = 4.0;

/// The end of the tube along the axis profile `p` (sample 0 is `back` px before the
/// last centre): walking out from the last centre, the first place from which the
/// profile stays at the background `bg` for a few px; the edge itself is the
/// half-level crossing between the level just inside and the background. An end face
/// seen face-on may be far dimmer than the body: the body–face boundary is an edge
/// too, but not the end, so "background" is judged in grey levels, not relative to
/// the body's contrast.
fn end_edge(p: &[f64], back: f64, bg: f64) -> Option<f64> {
    if !bg.is_finite() || p.len() < 8 {
        return None;
    }
    let centre = ((back / PROFILE_STEP_PX) as usize).min(p.len() - 1);
    let body = p[..=centre].iter().cloned().fold(f64::MIN, f64::max);
    let limit = TIP_BACKGROUND_GREY.max(TIP_BACKGROUND_FRACTION * (body - bg).abs());
    let run = (TIP_BACKGROUND_RUN_PX / PROFILE_STEP_PX) as usize;
    let is_bg = |k: usize| (p[k] - bg).abs() <= limit;
    let first_bg = (centre..p.len().saturating_sub(run)).find(|&k| (k..k + run).all(is_bg))?;
    // The edge: the last significant gradient extremum (either sign) before the
    // background starts — not the strongest, which may be the body–face boundary.
    let d = derivative(p);
    let (lo, hi) = (
        first_bg
            .saturating_sub((4.0 / PROFILE_STEP_PX) as usize)
            .max(1),
        (first_bg + 2).min(d.len() - 1),
    );
    let thr = TIP_MIN_GRADIENT * PROFILE_STEP_PX;
    let (mut bi, mut bv) = (lo, 0.0);
    for k in (lo..hi).rev() {
        let v = d[k].abs();
        if v >= thr && v >= d[k - 1].abs() && v >= d[k + 1].abs() {
            bi = k;
            bv = v;
            break;
        }
    }
    if bv / PROFILE_STEP_PX < TIP_MIN_GRADIENT {
        return None;
    }
    let pos = bi as f64 + parabola_offset(d[bi - 1].abs(), bv, d[bi + 1].abs());
    // A tube brighter than the background falls into it at the end: the shading
    // behind that step pulls its gradient peak inwards as at the tube's edges.
    if d[bi] < 0.0 {
        return Some(shading_corrected(
            &d,
            pos,
            bv,
            false,
            SHADING_SIGMA_PX / PROFILE_STEP_PX,
        ));
    }
    Some(pos)
}

/// The strongest gradient (grey/px) across an end found at `at`, along the axis
/// direction `along`: within 1 px of it on a profile from 3 px inside to 3 px beyond.
pub fn end_gradient(img: &GreyView, at: Vector2<f64>, along: Vector2<f64>) -> Option<f64> {
    const HALF_PX: f64 = 3.0;
    let n = (2.0 * HALF_PX / PROFILE_STEP_PX) as usize + 1;
    let prof: Vec<f64> = (0..n)
        .map(|k| img.sample(at + along * (k as f64 * PROFILE_STEP_PX - HALF_PX)))
        .collect::<Option<_>>()?;
    let d = derivative(&smooth(&prof));
    let mid = n / 2;
    let reach = (1.0 / PROFILE_STEP_PX) as usize;
    d[mid - reach..=mid + reach]
        .iter()
        .map(|v| v.abs() / PROFILE_STEP_PX)
        .reduce(f64::max)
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

/// One measured tube edge: where, how sharp, and on which side of the axis
/// (`side` = sign of `along × (edge − centre)`).
#[derive(Debug, Clone, Copy)]
pub struct Edge {
    pub px: Vector2<f64>,
    /// Gradient magnitude at the edge (grey levels per px): its localisation weight;
    /// 0 for an edge not found (a one-edge station), whose position is a guess.
    pub gradient: f64,
    pub side: f64,
}

#[derive(Debug, Clone)]
pub struct Centreline {
    /// Centre points from base to tip (px, distorted image coordinates).
    pub points: Vec<Vector2<f64>>,
    pub widths_px: Vec<f64>,
    /// Both tube edges at every station (same order as `points`).
    pub edges: Vec<[Edge; 2]>,
    /// One-edge stations traced past the last station with both edges (centre, edges
    /// — the lost one with gradient 0 — and width): clutter continuing the tube, or
    /// the tube itself where one limb is lost against its background.
    pub beyond: Vec<(Vector2<f64>, [Edge; 2], f64)>,
    /// The end found past those stations, if any: a candidate the two views decide.
    pub tip_beyond: Option<Vector2<f64>>,
    /// The end-face edge on the axis, if seen.
    pub tip: Option<Vector2<f64>>,
    /// The trace ran into the image border before the tip.
    pub left_image: bool,
    /// Background grey level beside the tube near its end.
    pub background_grey: f64,
    /// Tube width near its end (px).
    pub width_px: f64,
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
    let mut edges: Vec<[Edge; 2]> = Vec::new();
    let mut width = width_px;
    let mut along = dir.normalize();
    // The heading after the last station with both edges: the end search from that
    // station looks along it, not along where one-edge stations turned after it.
    let mut along_paired = along;
    let mut pos = start;
    let mut left_image = false;
    let mut misses = 0;
    let mut last_bg = f64::NAN;
    let mut contrasts: Vec<f64> = Vec::new();
    let mut singles_run = 0usize;
    for _ in 0..max_stations {
        let across = Vector2::new(-along.y, along.x);
        // Edges sit at ±w/2; ±0.85 w leaves room for the prediction to be off by a third of the width.
        let half = width * 0.85;
        let Some(prof) = img.profile(pos, along, across, half) else {
            left_image = true;
            break;
        };
        let d = derivative(&prof);
        let mid = (prof.len() / 2) as f64;
        let half_w = width / 2.0 / PROFILE_STEP_PX;
        // How far outside its predicted place an edge may be taken (samples).
        let reach = OUTER_REACH_WIDTHS * width / PROFILE_STEP_PX;
        // Rising edge before the centre, falling edge after it (bright tube): the
        // significant local extremum nearest to where the edge is predicted, so that
        // a shading ramp inside a side-lit tube is not taken for its edge.
        let (near_a, near_b) = (
            tube_edge(&d, mid - half_w, reach, true),
            tube_edge(&d, mid + half_w, reach, false),
        );
        let ok = near_a.zip(near_b).and_then(|((a, ga), (b, gb))| {
            let w = (b - a) * PROFILE_STEP_PX;
            // Once the trace is under way, each edge near where it is predicted: an
            // edge of clutter beside the tube would otherwise widen it step by step.
            let tol = PAIR_EDGE_TOL_WIDTHS * width / PROFILE_STEP_PX;
            let placed = points.len() < 3
                || ((a - (mid - half_w)).abs() <= tol && (b - (mid + half_w)).abs() <= tol);
            let good = ga >= MIN_EDGE_GRADIENT
                && gb >= MIN_EDGE_GRADIENT
                && placed
                && w >= WIDTH_RANGE.0 * width
                && w <= WIDTH_RANGE.1 * width;
            good.then_some((a, b, w, ga, gb))
        });
        // A pair whose weak edge is a fraction of the strong one and lies off its
        // predicted place while the strong one does not: the weak edge is a shading
        // ramp or noise beside a limb the light leaves as dark as the background,
        // and the midpoint would drag the trace off the tube; the strong edge places
        // the station alone. (Both off alike: the width is still being learnt.)
        let lopsided = ok.is_some_and(|(a, b, _, ga, gb)| {
            let off_a = (a - (mid - half_w)).abs() * PROFILE_STEP_PX;
            let off_b = (b - (mid + half_w)).abs() * PROFILE_STEP_PX;
            let (weak_off, strong_off) = if ga < gb {
                (off_a, off_b)
            } else {
                (off_b, off_a)
            };
            ga.min(gb) < LOPSIDED_GRADIENT * ga.max(gb)
                && weak_off > LOPSIDED_OFFSET * width
                && weak_off > 2.0 * strong_off
        });
        let ok = if lopsided { None } else { ok };
        // No pair: one edge where predicted still places the station (the other
        // lost against clutter as bright as the tube, or reversed by it, or a limb
        // the light leaves as dark as the background), the centre half the running
        // width inside it — from the first station on: there the prediction is the
        // calibrated base's own projection.
        let single = if ok.is_none() && singles_run < MAX_SINGLE_RUN {
            let tol = SINGLE_EDGE_TOL_WIDTHS * width / PROFILE_STEP_PX;
            let a = near_a
                .filter(|(a, g)| *g >= MIN_EDGE_GRADIENT && (a - (mid - half_w)).abs() <= tol);
            let b = near_b
                .filter(|(b, g)| *g >= MIN_EDGE_GRADIENT && (b - (mid + half_w)).abs() <= tol);
            match (a, b) {
                (Some(a), Some(b)) => {
                    // Both there but not a tube's width apart: the stronger of a
                    // lopsided pair, else the one nearer its place.
                    let a_first = if lopsided {
                        a.1 >= b.1
                    } else {
                        (a.0 - (mid - half_w)).abs() <= (b.0 - (mid + half_w)).abs()
                    };
                    if a_first {
                        Some((a, -1.0))
                    } else {
                        Some((b, 1.0))
                    }
                }
                (Some(a), None) => Some((a, -1.0)),
                (None, Some(b)) => Some((b, 1.0)),
                (None, None) => None,
            }
        } else {
            None
        };
        if let Some(((t, g), side)) = single {
            misses = 0;
            singles_run += 1;
            let at = -half + t * PROFILE_STEP_PX;
            let centre = pos + across * (at - side * width / 2.0);
            let found = Edge {
                px: pos + across * at,
                gradient: g,
                side,
            };
            let lost = Edge {
                px: centre + across * (-side * width / 2.0),
                gradient: 0.0,
                side: -side,
            };
            points.push(centre);
            edges.push(if side < 0.0 {
                [found, lost]
            } else {
                [lost, found]
            });
            widths.push(width);
            along = heading(&points, along);
            pos = centre + along * step_px;
            continue;
        }
        match ok {
            Some((a, b, w, ga, gb)) => {
                singles_run = 0;
                misses = 0;
                let c = -half + (a + b) / 2.0 * PROFILE_STEP_PX;
                let centre = pos + across * c;
                let nprof = prof.len();
                last_bg =
                    (prof[..3].iter().sum::<f64>() + prof[nprof - 3..].iter().sum::<f64>()) / 6.0;
                // Mean over the middle half of the tube (not its centre sample alone,
                // which a specular highlight can dominate).
                let (ia, ib) = ((a + (b - a) * 0.25) as usize, (a + (b - a) * 0.75) as usize);
                let inner = &prof[ia.min(nprof - 1)..=ib.min(nprof - 1)];
                contrasts.push(inner.iter().sum::<f64>() / inner.len() as f64 - last_bg);
                points.push(centre);
                edges.push([
                    Edge {
                        px: pos + across * (-half + a * PROFILE_STEP_PX),
                        gradient: ga,
                        side: -1.0,
                    },
                    Edge {
                        px: pos + across * (-half + b * PROFILE_STEP_PX),
                        gradient: gb,
                        side: 1.0,
                    },
                ]);
                widths.push(w);

                // A tube's image width changes slowly (perspective only): clutter
                // touching an edge must not widen it step by step.
                width = (0.8 * width + 0.2 * w)
                    .clamp(width * (1.0 - WIDTH_DRIFT), width * (1.0 + WIDTH_DRIFT));
                along = heading(&points, along);
                along_paired = along;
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
    // The trace ends on a station with both edges: one-edge stations after the last
    // of those may follow clutter beyond the tip. They are kept aside: a limb the
    // light leaves as dark as the background also ends in one-edge stations, and
    // there they are the tube, with its end beyond them.
    let mut beyond = Vec::new();
    while edges
        .last()
        .is_some_and(|e| e[0].gradient == 0.0 || e[1].gradient == 0.0)
    {
        if let (Some(p), Some(e), Some(w)) = (points.pop(), edges.pop(), widths.pop()) {
            beyond.push((p, e, w));
        }
    }
    beyond.reverse();
    if points.len() < 3 {
        return Err(TraceFailure::NoCatheter);
    }
    let last = points[points.len() - 1];
    // The end face: the strongest falling edge along the axis beyond the last centre.
    let mut tip = None;
    // A tube that fades into its background towards the end (lit from behind, or
    // turning away from the light) has no end we can trust: its outline dissolves
    // before the tube does.
    let faded = {
        let k = contrasts.len();
        let mut first: Vec<f64> = contrasts[..k.min(FADE_REFERENCE_STATIONS)].to_vec();
        first.sort_by(f64::total_cmp);
        let reference = first.get(first.len() / 2).copied().unwrap_or(0.0);
        let end = contrasts[k.saturating_sub(3)..].iter().sum::<f64>() / k.min(3).max(1) as f64;
        reference > 0.0 && end < FADE_FRACTION * reference
    };
    let mut tip_beyond = None;
    if !left_image && !faded {
        let back = width * 0.8;
        let reach = width * TIP_REACH_WIDTHS + step_px;
        match find_end(img, last, along_paired, width, last_bg, back, reach) {
            EndSearch::Found(t) => tip = Some(t),
            EndSearch::OutOfImage => left_image = true,
            EndSearch::NotFound => {}
        }
        if let Some((p, ..)) = beyond.last() {
            if let EndSearch::Found(t) = find_end(img, *p, along, width, last_bg, back, reach) {
                tip_beyond = Some(t);
            }
        }
    }
    Ok(Centreline {
        points,
        widths_px: widths,
        edges,
        beyond,
        tip_beyond,
        tip,
        left_image,
        background_grey: last_bg,
        width_px: width,
    })
}

/// The trace's direction: from the centre three stations back to the newest one
/// (steadier than the last step), or `along` while there are too few.
fn heading(points: &[Vector2<f64>], along: Vector2<f64>) -> Vector2<f64> {
    let k = points.len();
    if k < 4 {
        return along;
    }
    (points[k - 1] - points[k - 4])
        .try_normalize(1e-9)
        .unwrap_or(along)
}

/// Width of the span that differs from the background, across the axis at `c`
/// (px), or `None` when the line leaves the image.
fn span_px(
    img: &GreyView,
    c: Vector2<f64>,
    across: Vector2<f64>,
    width: f64,
    bg: f64,
    limit: f64,
) -> Option<f64> {
    let half = width;
    let inside =
        |t: f64| -> Option<bool> { img.sample(c + across * t).map(|v| (v - bg).abs() > limit) };
    if !inside(0.0)? {
        return Some(0.0);
    }
    let mut a = 0.0;
    while a < half && inside(-(a + 1.0))? {
        a += 1.0;
    }
    let mut b = 0.0;
    while b < half && inside(b + 1.0)? {
        b += 1.0;
    }
    Some(a + b + 1.0)
}

/// Probe for the tube's width this far (tube widths) inside a found end, and call a
/// span narrower than this fraction of the tube not tube.
const END_PROBE_WIDTHS: f64 = 0.35;
const NARROW_WIDTHS: f64 = 0.6;

/// Stations near the base that set the tube's reference contrast, and the fraction of
/// it below which the tube's end is taken as faded.
const FADE_REFERENCE_STATIONS: usize = 10;
const FADE_FRACTION: f64 = 0.2;

/// Outcome of an end-face search along an axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EndSearch {
    Found(Vector2<f64>),
    /// The search line leaves the image: the end may be outside it.
    OutOfImage,
    NotFound,
}

/// End candidates along an axis: the end found by [`find_end`], and the strongest
/// falling edge on the axis if it lies elsewhere. A dim end face seen face-on and a
/// dim blob of clutter beyond the tip look alike on one axis profile; the other view
/// decides between them.
pub fn end_candidates(
    img: &GreyView,
    from: Vector2<f64>,
    along: Vector2<f64>,
    width: f64,
    bg: f64,
    back: f64,
    reach: f64,
) -> Vec<Vector2<f64>> {
    let mut out = Vec::new();
    if let EndSearch::Found(t) = find_end(img, from, along, width, bg, back, reach) {
        out.push(t);
    }
    let n = ((reach + back) / PROFILE_STEP_PX) as usize + 1;
    let prof: Option<Vec<f64>> = (0..n)
        .map(|k| img.sample(from + along * (-back + k as f64 * PROFILE_STEP_PX)))
        .collect();
    if let Some(prof) = prof {
        let d = derivative(&smooth(&prof));
        if let Some((i, g)) = extreme(&d, 1, d.len() - 1, false) {
            let t = from + along * (-back + i * PROFILE_STEP_PX);
            if g >= MIN_EDGE_GRADIENT && out.iter().all(|o| (o - t).norm() > 1.0) {
                out.push(t);
            }
        }
    }
    out
}

/// Searches the tube's end along `along` from `from` (a point on the axis inside the
/// tube), `back` px behind it to `reach` px beyond; `bg` is the local background.
pub fn find_end(
    img: &GreyView,
    from: Vector2<f64>,
    along: Vector2<f64>,
    width: f64,
    bg: f64,
    back: f64,
    reach: f64,
) -> EndSearch {
    let n = ((reach + back) / PROFILE_STEP_PX) as usize + 1;
    let across = Vector2::new(-along.y, along.x);
    let mut prof = Vec::with_capacity(n);
    for k in 0..n {
        let t = -back + k as f64 * PROFILE_STEP_PX;
        let mut acc = 0.0;
        // Close to the axis: the end outline is curved, lines far off it end early.
        for o in [-0.08, 0.0, 0.08] {
            match img.sample(from + along * t + across * (o * width)) {
                Some(v) => acc += v,
                None => return EndSearch::OutOfImage,
            }
        }
        prof.push(acc / 3.0);
    }
    let prof = smooth(&prof);
    let d = derivative(&prof);
    // Fallback when the profile never settles to the background (clutter beyond the
    // tip): the strongest falling edge.
    let end = end_edge(&prof, back, bg).or_else(|| {
        extreme(&d, 1, d.len() - 1, false)
            .filter(|(_, g)| *g >= MIN_EDGE_GRADIENT)
            .map(|(i, _)| i)
    });
    let body = prof[..((back / PROFILE_STEP_PX) as usize).min(prof.len() - 1) + 1]
        .iter()
        .cloned()
        .fold(f64::MIN, f64::max);
    let limit = TIP_BACKGROUND_GREY.max(TIP_BACKGROUND_FRACTION * (body - bg).abs());
    let at = |i: f64| from + along * (-back + i * PROFILE_STEP_PX);
    match end {
        Some(i) => {
            // Something narrower than the tube continuing its axis (a bar of clutter
            // touching the tip) is not tube: if the span just inside the found end is
            // narrow, the end is where the span first became narrow.
            let probe = at(i) - along * (END_PROBE_WIDTHS * width);
            if span_px(img, probe, across, width, bg, limit)
                .is_some_and(|w| w < NARROW_WIDTHS * width)
            {
                let mut t = 0.0;
                while t < reach + back {
                    let c = from + along * (t - back);
                    if span_px(img, c, across, width, bg, limit)
                        .is_some_and(|w| w < NARROW_WIDTHS * width)
                    {
                        // The end edge near there, on the axis profile.
                        let k = (t / PROFILE_STEP_PX) as usize;
                        let lo = k
                            .saturating_sub((0.5 * width / PROFILE_STEP_PX) as usize)
                            .max(1);
                        let hi = (k + (0.4 * width / PROFILE_STEP_PX) as usize).min(d.len() - 1);
                        if let Some((j, _)) = extreme(&d, lo, hi, false) {
                            return EndSearch::Found(at(j));
                        }
                        return EndSearch::Found(c);
                    }
                    t += 1.0;
                }
            }
            EndSearch::Found(at(i))
        }
        None => EndSearch::NotFound,
    }
}

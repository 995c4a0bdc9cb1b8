//! The end of the tube along its axis: where the axis profile returns to the
//! background (or the strongest falling edge), cut back where something narrower
//! than the tube continues it.

use super::edge::{shading_corrected, SHADING_SIGMA_PX};
use super::profile::{
    derivative, extreme, parabola_offset, smooth, GreyView, TubeEnd, PROFILE_STEP_PX,
};
use nalgebra::Vector2;

/// How far beyond the last centre the end face is searched (tube widths): a face
/// seen face-on extends about one width beyond the body's end.
pub(crate) const TIP_REACH_WIDTHS: f64 = 2.2;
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
/// Lines off the axis (fraction of the tube's width) an axis profile averages:
/// close to it, since the end outline is curved and lines far off it end early.
pub(crate) const AXIS_LINES_WIDTHS: [f64; 3] = [-0.08, 0.0, 0.08];

/// The end of the tube along the axis profile `p` (sample 0 is `back` px before the
/// last centre): walking out from the last centre, the first place from which the
/// profile stays at the background `bg` (or, for a tube ending in a cap, beyond it,
/// away from the tube's level) for a few px; the edge itself is the
/// half-level crossing between the level just inside and the background. An end face
/// seen face-on may be far dimmer than the body: the body–face boundary is an edge
/// too, but not the end, so "background" is judged in grey levels, not relative to
/// the body's contrast.
fn end_edge(p: &[f64], back: f64, bg: f64, tube_end: TubeEnd) -> Option<f64> {
    if !bg.is_finite() || p.len() < 8 {
        return None;
    }
    let centre = ((back / PROFILE_STEP_PX) as usize).min(p.len() - 1);
    let body = p[..=centre].iter().cloned().fold(f64::MIN, f64::max);
    let limit = TIP_BACKGROUND_GREY.max(TIP_BACKGROUND_FRACTION * (body - bg).abs());
    let run = (TIP_BACKGROUND_RUN_PX / PROFILE_STEP_PX) as usize;
    // A tube that ends in a cap ends where its level does: the cap may lie beyond
    // the background, away from the tube's level (darker than the background behind
    // a bright tube). A free end's face may be dimmer than the background: there
    // only the background itself ends the tube.
    let side = (body - bg).signum();
    let is_bg = |k: usize| match tube_end {
        TubeEnd::Free => (p[k] - bg).abs() <= limit,
        TubeEnd::Cap => (p[k] - bg) * side <= limit,
    };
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

/// How far the tube's grey just before an end found at `at` (the axis direction
/// `along`) stands above the ground's just past it, in the ground's own noise σ
/// (its pixels' robust scatter). Near 0, the last stretch before the reading is
/// of the ground's grey too: the tube may go on past it unseen, as a face or a
/// side turned from the light does. `None` when the patches leave the image or the
/// ground has no scatter to measure (an image without noise).
pub fn end_step_sigmas(img: &GreyView, at: Vector2<f64>, along: Vector2<f64>) -> Option<f64> {
    let along = along.try_normalize(1e-12)?;
    let across = Vector2::new(-along.y, along.x);
    let pixels = |steps: std::ops::RangeInclusive<i32>, half: i32| -> Option<Vec<f64>> {
        let mut v = Vec::new();
        for k in steps {
            for l in -half..=half {
                let p = at + along * f64::from(k) + across * f64::from(l);
                v.push(img.sample(p.map(f64::round))?);
            }
        }
        Some(v)
    };
    let inside = pixels(-END_STEP_INSIDE_PX..=-1, END_STEP_INSIDE_HALF_PX)?;
    let ground = pixels(1..=END_STEP_GROUND_PX, END_STEP_GROUND_HALF_PX)?;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let level = mean(&ground);
    let step = mean(&inside) - level;
    // σ from the mean absolute deviation (× √(π/2) for Gaussian noise): integer
    // greys leave a median of deviations at 0 or 1 where σ is about 1.
    let deviation: Vec<f64> = ground.iter().map(|g| (g - level).abs()).collect();
    let sigma = (std::f64::consts::PI / 2.0).sqrt() * mean(&deviation);
    (sigma > 0.0).then(|| step / sigma)
}

/// The patches [`end_step_sigmas`] compares: the tube from this far inside the end
/// (px, 5 wide: 15 pixels), the ground out to this far past it (px, 7 wide: 42
/// pixels, whose σ is then good to about 12 %).
const END_STEP_INSIDE_PX: i32 = 3;
const END_STEP_INSIDE_HALF_PX: i32 = 2;
const END_STEP_GROUND_PX: i32 = 6;
const END_STEP_GROUND_HALF_PX: i32 = 3;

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
            if g >= img.min_edge_gradient && out.iter().all(|o| (o - t).norm() > 1.0) {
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
    // The line is read up to the image border: a tip close to the border has its end
    // and the background past it inside the image, though the full reach is not.
    let mut cut = false;
    'samples: for k in 0..n {
        let t = -back + k as f64 * PROFILE_STEP_PX;
        let mut acc = 0.0;
        for o in AXIS_LINES_WIDTHS {
            match img.sample(from + along * t + across * (o * width)) {
                Some(v) => acc += v,
                None => {
                    cut = true;
                    break 'samples;
                }
            }
        }
        prof.push(acc / AXIS_LINES_WIDTHS.len() as f64);
    }
    if cut && prof.len() * 2 < n {
        return EndSearch::OutOfImage;
    }
    let prof = smooth(&prof);
    let d = derivative(&prof);
    // Fallback when the profile never settles to the background (clutter beyond the
    // tip): the strongest falling edge — not on a line the border cut, where the end
    // may lie past it.
    let end = match end_edge(&prof, back, bg, img.tube_end) {
        Some(i) => Some(i),
        None if cut => return EndSearch::OutOfImage,
        None => extreme(&d, 1, d.len() - 1, false)
            .filter(|(_, g)| *g >= img.min_edge_gradient)
            .map(|(i, _)| i),
    };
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

/// Lines this far off the axis (fraction of the tube's width) read the end's shape:
/// inside the silhouette's blur, where the rim ellipse has bent well away from its
/// vertex.
const SHAPE_OFFSET_WIDTHS: f64 = 0.35;

/// How the tube's end found at `at` bends, read on the axis and on two lines
/// [`SHAPE_OFFSET_WIDTHS`] off it, each the strongest falling edge within `reach` px
/// of `at` along `along`: the mean along-axis offset (px) of the off-axis ends from
/// the axis end. Negative: a convex end (the far rim of the face, or of a face seen
/// from behind, ends the outline); positive: a concave one (a dim face seen from its
/// front cuts into the bright body: its near rim). `None` where a line leaves the
/// image or holds no edge above the image's threshold.
pub fn end_bulge_px(
    img: &GreyView,
    at: Vector2<f64>,
    along: Vector2<f64>,
    width: f64,
    reach: f64,
) -> Option<f64> {
    let across = Vector2::new(-along.y, along.x);
    let n = (2.0 * reach / PROFILE_STEP_PX) as usize + 1;
    let end_on = |offset: f64| -> Option<f64> {
        let prof: Vec<f64> = (0..n)
            .map(|k| {
                img.sample(at + across * offset + along * (k as f64 * PROFILE_STEP_PX - reach))
            })
            .collect::<Option<_>>()?;
        let d = derivative(&smooth(&prof));
        let (i, g) = extreme(&d, 1, d.len() - 1, false)?;
        (g >= img.min_edge_gradient).then_some(i * PROFILE_STEP_PX - reach)
    };
    let o = SHAPE_OFFSET_WIDTHS * width;
    let (axis, a, b) = (end_on(0.0)?, end_on(-o)?, end_on(o)?);
    Some(0.5 * (a + b) - axis)
}

/// Along-axis offsets (px past an end candidate) of the regions [`face_levels`]
/// reads: the face from clear of the candidate's blur to short of the far rim, the
/// background past the far rim, the body before the candidate.
const FACE_CLEAR_PX: f64 = 2.5;
const FACE_SHORT_OF_RIM_PX: f64 = 1.0;
const BEYOND_RIM_PX: (f64, f64) = (2.5, 5.0);
const BODY_BEFORE_PX: (f64, f64) = (-4.0, -2.5);
/// The regions span this fraction of the tube's width across the axis.
const FACE_HALF_SPAN_WIDTHS: f64 = 0.3;

/// Mean grey levels around an end candidate that may be the near rim of a face seen
/// from its front, the far rim lying `gap_px` past it along `along`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaceLevels {
    pub body: f64,
    /// Between the candidate and where the far rim would be.
    pub face: f64,
    /// Past where the far rim would be.
    pub beyond: f64,
}

/// [`FaceLevels`] of a candidate at `at`; `None` where the face region is too short
/// to read clear of the blur or a region leaves the image.
pub fn face_levels(
    img: &GreyView,
    at: Vector2<f64>,
    along: Vector2<f64>,
    width: f64,
    gap_px: f64,
) -> Option<FaceLevels> {
    let face_to = gap_px - FACE_SHORT_OF_RIM_PX;
    if face_to < FACE_CLEAR_PX {
        return None;
    }
    let across = Vector2::new(-along.y, along.x);
    let half = FACE_HALF_SPAN_WIDTHS * width;
    let mean = |from: f64, to: f64| -> Option<f64> {
        let (mut sum, mut n) = (0.0, 0usize);
        let mut t = from;
        while t <= to + 1e-9 {
            let mut u = -half;
            while u <= half + 1e-9 {
                sum += img.sample(at + along * t + across * u)?;
                n += 1;
                u += 1.0;
            }
            t += PROFILE_STEP_PX;
        }
        (n > 0).then(|| sum / n as f64)
    };
    Some(FaceLevels {
        body: mean(BODY_BEFORE_PX.0, BODY_BEFORE_PX.1)?,
        face: mean(FACE_CLEAR_PX, face_to)?,
        beyond: mean(gap_px + BEYOND_RIM_PX.0, gap_px + BEYOND_RIM_PX.1)?,
    })
}

#[cfg(test)]
mod tests {
    use super::super::profile::Polarity;
    use super::*;

    /// 80 × 120 px: a tube x 28–52 (200 grey) down the image on 80, its end the
    /// curve `end_y(u)` of u = (x − 40) / 12 (4 × 4 supersampled).
    fn ended_tube(end_y: impl Fn(f64) -> f64) -> Vec<u8> {
        let (w, h) = (80usize, 120usize);
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let mut cover = 0.0f64;
                for sx in 0..4 {
                    for sy in 0..4 {
                        let (px, py) = (x - 0.375 + 0.25 * sx as f64, y - 0.375 + 0.25 * sy as f64);
                        let u = (px - 40.0) / 12.0;
                        if u.abs() <= 1.0 && py < end_y(u) {
                            cover += 1.0 / 16.0;
                        }
                    }
                }
                (80.0 + 120.0 * cover).round() as u8
            })
            .collect()
    }

    /// A tube (200 grey on 80) ending at y = 72, then a face of its own level 4 px
    /// deep (a dim face seen from its front: 110 grey) or none: the face region reads
    /// the face's level or the background's, the region past the far rim the
    /// background's, the body the tube's.
    #[test]
    fn face_levels_read_a_dim_face_past_its_near_rim() {
        let (w, h) = (80usize, 120usize);
        let image = |face: u8| -> Vec<u8> {
            (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    match (x, y) {
                        (28..=51, 0..=71) => 200,
                        (28..=51, 72..=75) => face,
                        _ => 80,
                    }
                })
                .collect()
        };
        let down = Vector2::new(0.0, 1.0);
        for (face, expected) in [(110u8, 110.0), (80, 80.0)] {
            let data = image(face);
            let img = GreyView::new(&data, w, h, Polarity::Bright, Default::default());
            let l = face_levels(&img, Vector2::new(40.0, 71.5), down, 24.0, 4.5).unwrap();
            assert!((l.body - 200.0).abs() < 1e-9, "{l:?}");
            assert!((l.face - expected).abs() < 1e-9, "{l:?}");
            assert!((l.beyond - 80.0).abs() < 1e-9, "{l:?}");
        }
        let data = image(110);
        let img = GreyView::new(&data, w, h, Polarity::Bright, Default::default());
        assert_eq!(
            face_levels(&img, Vector2::new(40.0, 71.5), down, 24.0, 3.0),
            None
        );
    }

    /// A tube (x 28–51) ending at y = 72 on a ground of 80 with Gaussian noise of
    /// σ 2: its step in the ground's σ is (tube − ground) / 2 within three SDs of
    /// its reading — the two means' (√(1/15 + 1/42) = 0.30 σ) and the σ's own, read
    /// from 42 pixels (the mean absolute deviation's relative SD is 0.76 / √n, 12 %);
    /// a tube of the ground's grey reads about 0; a ground without noise has no σ
    /// to measure by.
    #[test]
    fn an_end_step_is_measured_in_the_grounds_noise() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let (w, h) = (80usize, 120usize);
        let image = |tube: f64, sigma: f64, seed: u64| -> Vec<u8> {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let noise = Normal::new(0.0, sigma.max(1e-12)).unwrap();
            (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    let level = if (28..=51).contains(&x) && y < 72 {
                        tube
                    } else {
                        80.0
                    };
                    let n = if sigma > 0.0 {
                        noise.sample(&mut rng)
                    } else {
                        0.0
                    };
                    (level + n).round().clamp(0.0, 255.0) as u8
                })
                .collect()
        };
        let down = Vector2::new(0.0, 1.0);
        let at = Vector2::new(40.0, 71.5);
        for (tube, expected) in [(100.0, 10.0f64), (86.0, 3.0), (80.0, 0.0)] {
            for seed in 0..4 {
                let data = image(tube, 2.0, seed);
                let img = GreyView::new(&data, w, h, Polarity::Bright, Default::default());
                let s = end_step_sigmas(&img, at, down).unwrap();
                let sd = (1.0f64 / 15.0 + 1.0 / 42.0 + (0.12f64 * expected).powi(2)).sqrt();
                assert!(
                    (s - expected).abs() <= 3.0 * sd,
                    "tube {tube}, seed {seed}: {s}"
                );
            }
        }
        let data = image(100.0, 0.0, 0);
        let img = GreyView::new(&data, w, h, Polarity::Bright, Default::default());
        assert_eq!(end_step_sigmas(&img, at, down), None);
    }

    /// A rounded (convex) end and one a dim face cuts into (concave), 8 px deep: on
    /// lines 0.35 widths (8.4 px, u = 0.7) off the axis the end lies 8 (1 − √0.51)
    /// = 2.29 px before, resp. after, the axis end.
    #[test]
    fn the_end_bulge_tells_a_convex_end_from_a_concave_one() {
        let convex = ended_tube(|u| 72.0 + 8.0 * (1.0 - u * u).sqrt());
        let concave = ended_tube(|u| 80.0 - 8.0 * (1.0 - u * u).sqrt());
        let down = Vector2::new(0.0, 1.0);
        for (data, axis_y, expected) in [(&convex, 80.0, -2.29), (&concave, 72.0, 2.29)] {
            let img = GreyView::new(data, 80, 120, Polarity::Bright, Default::default());
            let b = end_bulge_px(&img, Vector2::new(40.0, axis_y), down, 24.0, 8.0).unwrap();
            assert!((b - expected).abs() < 0.5, "bulge {b}, expected {expected}");
        }
    }
}

//! The tube's end read as a model of it: along the axis, the body, then the end
//! face seen from its front (a level of its own, `gap` px deep), then the
//! background, each boundary a blurred step. Where the face is neither as bright as
//! the body nor as dark as the background, the fall at the end has a shoulder and
//! the step onto it is the face's near rim; a reading that waits for the profile to
//! return to the background takes that step for the far rim, one face depth short.

use super::end::AXIS_LINES_WIDTHS;
use super::profile::{smooth, GreyView, PROFILE_STEP_PX};
use nalgebra::{Matrix3, Vector2, Vector3};

/// The axis profile runs this far (px) before the candidate and past the far rim.
const MARGIN_PX: f64 = 8.0;
/// The near rim is searched from this far before the candidate's far-rim reading
/// to this far past the candidate (px), in steps of [`NEAR_RIM_STEP_PX`].
const SEARCH_PX: f64 = 3.0;
const NEAR_RIM_STEP_PX: f64 = 0.1;
/// Blurs (σ, px, of the smoothed profile) the steps are fitted with: optical blur,
/// pixels and the profile's own smoothing together span about this range.
const BLURS_PX: [f64; 3] = [0.9, 1.2, 1.5];

/// A face shows as a level of its own when its share of the body's contrast over
/// the background lies in this range: outside it the profile is one step, which a
/// face as bright as the body (the step its far rim) and one as dark as the
/// background (the step its near rim) explain alike.
pub const FACE_SHARE_RANGE: (f64, f64) = (0.15, 0.7);
/// … and it stands this many grey levels clear of both neighbours.
const FACE_CLEAR_GREY: f64 = 4.0;

/// The two-step model fitted to the axis profile at an end candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaceSteps {
    /// Where the near rim lies (px along the axis from the candidate, + beyond it).
    pub near_rim_px: f64,
    /// Body, face and background levels (grey, in the view's polarity).
    pub body: f64,
    pub face: f64,
    pub background: f64,
    /// The fitted blur (px).
    pub blur_px: f64,
}

impl FaceSteps {
    /// The face's level as a share of the body's contrast over the background.
    pub fn face_share(&self) -> f64 {
        let contrast = self.body - self.background;
        if contrast.abs() < 1e-9 {
            return 0.0;
        }
        (self.face - self.background) / contrast
    }

    /// Whether the profile shows the face as a level of its own (see
    /// [`FACE_SHARE_RANGE`]), so that the near rim is read, not guessed; not at the
    /// widest blur tried, where the tail of one step blurred more than the model
    /// allows reads as a shoulder (tuning seeds: the near rim then > 1 px off in a
    /// fifth of the ends, against 2 % at the narrower blurs).
    pub fn shows_face(&self) -> bool {
        let share = self.face_share();
        self.blur_px < BLURS_PX[BLURS_PX.len() - 1]
            && share >= FACE_SHARE_RANGE.0
            && share <= FACE_SHARE_RANGE.1
            && self.face - self.background >= FACE_CLEAR_GREY
            && self.body - self.face >= FACE_CLEAR_GREY
    }
}

/// Standard normal cumulative distribution.
fn phi(x: f64) -> f64 {
    0.5 * (1.0 + libm::erf(x * std::f64::consts::FRAC_1_SQRT_2))
}

/// Fits body → face → background to the axis profile at the end candidate `at`
/// (`along` the projected axis, pointing out of the tube; a face `gap_px` deep from
/// its near to its far rim; a tube `width` px wide): over the near rim's place
/// from `gap_px` + [`SEARCH_PX`] before the candidate to [`SEARCH_PX`] past it and the
/// blurs [`BLURS_PX`], the three levels solved linearly. `None` where the profile
/// leaves the image, the best near rim lies at the search's edge, or the levels are
/// undetermined.
pub fn face_steps(
    img: &GreyView,
    at: Vector2<f64>,
    along: Vector2<f64>,
    width: f64,
    gap_px: f64,
) -> Option<FaceSteps> {
    if !(gap_px > 0.0 && width > 0.0) {
        return None;
    }
    let across = Vector2::new(-along.y, along.x);
    let n = ((gap_px + 2.0 * MARGIN_PX) / PROFILE_STEP_PX) as usize + 1;
    let t_of = |k: usize| -MARGIN_PX + k as f64 * PROFILE_STEP_PX;
    let mut raw = Vec::with_capacity(n);
    for k in 0..n {
        let mut sum = 0.0;
        for o in AXIS_LINES_WIDTHS {
            sum += img.sample(at + along * t_of(k) + across * (o * width))?;
        }
        raw.push(sum / AXIS_LINES_WIDTHS.len() as f64);
    }
    let p = smooth(&raw);
    let sum_p2: f64 = p.iter().map(|v| v * v).sum();
    let steps = ((2.0 * SEARCH_PX + gap_px) / NEAR_RIM_STEP_PX).round() as usize;
    // Near rim j and sample k: (c − t) / step = u + (margin − search − gap) / step and
    // (c + gap − t) / step = u + (margin − search) / step with u = j − k·samples per
    // step, so each blur's steps come from two tables over u.
    let per_sample = (PROFILE_STEP_PX / NEAR_RIM_STEP_PX).round() as usize;
    let u_min = -((per_sample * (n - 1)) as f64);
    let offsets = [MARGIN_PX - SEARCH_PX - gap_px, MARGIN_PX - SEARCH_PX];
    let mut best: Option<(f64, usize, FaceSteps)> = None;
    for blur_px in BLURS_PX {
        let table = |offset: f64| -> Vec<f64> {
            (0..=steps + per_sample * (n - 1))
                .map(|i| phi(((u_min + i as f64) * NEAR_RIM_STEP_PX + offset) / blur_px))
                .collect()
        };
        let (at_near, at_far) = (table(offsets[0]), table(offsets[1]));
        for j in 0..=steps {
            // The normal equations' sums, columns (1, s, f).
            let (mut s, mut f, mut ss, mut sf, mut ff) = (0.0, 0.0, 0.0, 0.0, 0.0);
            let (mut p1, mut ps, mut pf) = (0.0, 0.0, 0.0);
            for (k, v) in p.iter().enumerate() {
                let i = j + per_sample * (n - 1 - k);
                let (a, b) = (at_near[i], at_far[i] - at_near[i]);
                s += a;
                f += b;
                ss += a * a;
                sf += a * b;
                ff += b * b;
                p1 += v;
                ps += a * v;
                pf += b * v;
            }
            let normal = Matrix3::new(n as f64, s, f, s, ss, sf, f, sf, ff);
            let rhs = Vector3::new(p1, ps, pf);
            let Some(levels) = normal.try_inverse().map(|inv| inv * rhs) else {
                continue;
            };
            // Σ (p − X l)² at the least-squares levels.
            let cost = sum_p2 - levels.dot(&rhs);
            if best.as_ref().is_none_or(|b| cost < b.0) {
                let background = levels[0];
                best = Some((
                    cost,
                    j,
                    FaceSteps {
                        near_rim_px: -gap_px - SEARCH_PX + j as f64 * NEAR_RIM_STEP_PX,
                        body: background + levels[1],
                        face: background + levels[2],
                        background,
                        blur_px,
                    },
                ));
            }
        }
    }
    let (_, j, fit) = best?;
    (j > 0 && j < steps).then_some(fit)
}

#[cfg(test)]
mod tests {
    use super::super::profile::Polarity;
    use super::*;

    /// 80 × 120 px, a tube x 28–52 down the image: the body (200 grey) to y = 70,
    /// the face (`face` grey) to 70 + `gap`, then the background (80); 8 × 8
    /// supersampled, then blurred by a 3 × 3 binomial (σ ≈ 0.7 px).
    fn ended(face: f64, gap: f64) -> Vec<u8> {
        let (w, h) = (80usize, 120usize);
        let level = |x: f64, y: f64| {
            if !(28.0..52.0).contains(&x) {
                80.0
            } else if y < 70.0 {
                200.0
            } else if y < 70.0 + gap {
                face
            } else {
                80.0
            }
        };
        let sharp: Vec<f64> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let mut sum = 0.0;
                for sx in 0..8 {
                    for sy in 0..8 {
                        sum += level(
                            x - 0.5 + (sx as f64 + 0.5) / 8.0,
                            y - 0.5 + (sy as f64 + 0.5) / 8.0,
                        );
                    }
                }
                sum / 64.0
            })
            .collect();
        let k = [0.25, 0.5, 0.25];
        (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let mut v = 0.0;
                for (dy, ky) in k.iter().enumerate() {
                    for (dx, kx) in k.iter().enumerate() {
                        let xx = (x + dx).saturating_sub(1).min(w - 1);
                        let yy = (y + dy).saturating_sub(1).min(h - 1);
                        v += kx * ky * sharp[yy * w + xx];
                    }
                }
                v.round() as u8
            })
            .collect()
    }

    #[test]
    fn a_face_of_its_own_level_puts_the_near_rim_at_the_step_onto_it() {
        // A face at 130 grey (share 0.42), 4 px deep; the candidate read 0.6 px past
        // the near rim (y 70: pixel centres are whole numbers).
        let data = ended(130.0, 4.0);
        let img = GreyView::new(&data, 80, 120, Polarity::Bright, Default::default());
        let down = Vector2::new(0.0, 1.0);
        let f = face_steps(&img, Vector2::new(40.0, 70.6), down, 24.0, 4.0).unwrap();
        assert!(f.shows_face(), "{f:?}");
        assert!((f.face_share() - 0.42).abs() < 0.08, "{f:?}");
        let near_y = 70.6 + f.near_rim_px;
        assert!(
            (near_y - 70.0).abs() < 0.25,
            "near rim at y {near_y}: {f:?}"
        );
    }

    #[test]
    fn a_single_step_shows_no_face() {
        // A face as dark as the background, and one as bright as the body: one step,
        // which either rim explains.
        let down = Vector2::new(0.0, 1.0);
        for face in [80.0, 200.0] {
            let data = ended(face, 4.0);
            let img = GreyView::new(&data, 80, 120, Polarity::Bright, Default::default());
            let at = Vector2::new(40.0, if face > 100.0 { 74.0 } else { 70.0 });
            if let Some(f) = face_steps(&img, at, down, 24.0, 4.0) {
                assert!(!f.shows_face(), "face {face}: {f:?}");
            }
        }
    }
}

//! A predicted cross-section looked up in an image: are the tube's two edges where
//! a shape puts them? The fit's checks against the images and the tracker read the
//! image this way, from a prediction rather than a search.

use super::edge::tube_edge_above;
use super::profile::{derivative, GreyView, PROFILE_STEP_PX};
use nalgebra::Vector2;

/// An edge at a predicted place needs this fraction of the image's edge threshold
/// ([`GreyView::min_edge_gradient`]): that an edge is expected there already counts
/// for it, and a dim limb's may be weak.
const PROBE_THRESHOLD_FRACTION: f64 = 0.6;
/// Each edge's profile reaches this far (px) beyond the tolerance on either side:
/// the blurred edge's rise and the shading inside it (the edge model reads 2.5 σ in).
const WINDOW_MARGIN_PX: f64 = 5.0;

/// A cross-section's parts, in half-widths from the axis: its middle reaches this
/// far, its shoulders lie between these two (clear of the middle and of the edges'
/// blur), and its outside between these two (past the blur on the other side).
const MIDDLE_HALF_WIDTHS: f64 = 0.25;
const SHOULDER_HALF_WIDTHS: (f64, f64) = (0.4, 0.8);
const OUTSIDE_HALF_WIDTHS: (f64, f64) = (1.5, 2.2);

/// A cross-section of the tube as a shape predicts it in one image: the projected
/// axis point, the axis direction there, and both silhouette points (the first on
/// the side where `along × (edge − centre)` is negative).
#[derive(Debug, Clone, Copy)]
pub struct PredictedSection {
    pub centre_px: Vector2<f64>,
    pub along: Vector2<f64>,
    pub edges_px: [Vector2<f64>; 2],
}

/// What the image shows at a predicted cross-section: each edge found within the
/// tolerance of its predicted place, as (position px, gradient grey/px).
#[derive(Debug, Clone, Copy, Default)]
pub struct ProbedSection {
    pub edges: [Option<ProbedEdge>; 2],
    /// The profile left the image.
    pub outside: bool,
}

#[derive(Debug, Clone, Copy)]
pub struct ProbedEdge {
    pub px: Vector2<f64>,
    pub gradient: f64,
    /// Found minus predicted, across the axis (px).
    pub offset_px: f64,
}

impl ProbedSection {
    /// Edges found at their places: 0, 1 or 2.
    pub fn found(&self) -> usize {
        self.edges.iter().filter(|e| e.is_some()).count()
    }
}

/// Looks for both edges of `section` in `img`, each the significant gradient
/// extremum of the tube's polarity nearest its predicted place, taken only within
/// `tol_px` of it (the same edge model as the trace: outline and shading terms, but
/// an absolute threshold: a dim limb beside a bright one still counts).
pub fn probe_section(img: &GreyView, section: &PredictedSection, tol_px: f64) -> ProbedSection {
    let across = Vector2::new(-section.along.y, section.along.x);
    // Predicted edges along `across` relative to the centre; the rising edge (onto a
    // bright tube) is the one at the lower coordinate.
    let t = section
        .edges_px
        .map(|e| (e - section.centre_px).dot(&across));
    if !((t[1] - t[0]).abs() > 1.0) {
        return ProbedSection::default();
    }
    // A short profile around each predicted edge: the tolerance, and room for the
    // edge model's walk to the outline and its look at the shading inside.
    let half = tol_px + WINDOW_MARGIN_PX;
    let reach = tol_px / PROFILE_STEP_PX;
    let thr = PROBE_THRESHOLD_FRACTION * img.min_edge_gradient * PROFILE_STEP_PX;
    let mut edges = [None; 2];
    for (k, e) in edges.iter_mut().enumerate() {
        let at = section.centre_px + across * t[k];
        let Some(samples) = img.profile(at, section.along, across, half) else {
            return ProbedSection {
                outside: true,
                ..Default::default()
            };
        };
        let d = derivative(&samples);
        let rising = t[k] < t[1 - k];
        let predicted = half / PROFILE_STEP_PX;
        if let Some((pos, g)) =
            tube_edge_above(&d, predicted, reach, rising, thr, img.min_edge_gradient)
        {
            let offset = (pos - predicted) * PROFILE_STEP_PX;
            if offset.abs() <= tol_px {
                *e = Some(ProbedEdge {
                    px: at + across * offset,
                    gradient: g,
                    offset_px: offset,
                });
            }
        }
    }
    ProbedSection {
        edges,
        outside: false,
    }
}

/// Looks for one outline edge of the tube near `at_px`, where the tube lies on the
/// far side from `outward` (unit): the significant gradient extremum of the tube's
/// polarity nearest `at_px` across the outline, within `tol_px` of it, with the
/// same edge model and threshold as [`probe_section`]; its `offset_px` is along
/// `outward`. `None` where there is none or the profile leaves the image.
pub fn probe_edge(
    img: &GreyView,
    at_px: Vector2<f64>,
    outward: Vector2<f64>,
    tol_px: f64,
) -> Option<ProbedEdge> {
    // Across from outside into the tube: the edge rises onto a bright tube.
    let across = -outward;
    let along = Vector2::new(-across.y, across.x);
    let half = tol_px + WINDOW_MARGIN_PX;
    let samples = img.profile(at_px, along, across, half)?;
    let d = derivative(&samples);
    let predicted = half / PROFILE_STEP_PX;
    let thr = PROBE_THRESHOLD_FRACTION * img.min_edge_gradient * PROFILE_STEP_PX;
    let (pos, g) = tube_edge_above(
        &d,
        predicted,
        tol_px / PROFILE_STEP_PX,
        true,
        thr,
        img.min_edge_gradient,
    )?;
    let offset = (pos - predicted) * PROFILE_STEP_PX;
    (offset.abs() <= tol_px).then(|| ProbedEdge {
        px: at_px + across * offset,
        gradient: g,
        offset_px: -offset,
    })
}

/// A cross-section's contrast in three parts: its middle and both shoulders, each
/// the mean grey there minus the mean just outside both edges (the polarity's way
/// round). A tube fills all three, even shaded (the light dims them, it does not
/// empty one); a bar of clutter narrower than the tube fills the middle alone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SectionContrast {
    /// Grey levels: first shoulder (towards `edges_px[0]`'s side of `across`), middle,
    /// second shoulder.
    pub parts: [f64; 3],
}

/// [`SectionContrast`] of `sec` in `img`; `None` where the profile leaves the image.
pub fn section_contrast(img: &GreyView, sec: &PredictedSection) -> Option<SectionContrast> {
    let across = Vector2::new(-sec.along.y, sec.along.x);
    let hw = 0.5 * (sec.edges_px[0] - sec.edges_px[1]).norm();
    let half = OUTSIDE_HALF_WIDTHS.1 * hw;
    let samples = img.profile(sec.centre_px, sec.along, across, half)?;
    let mut sums = [(0.0, 0usize); 4];
    for (i, v) in samples.iter().enumerate() {
        let t = (-half + i as f64 * PROFILE_STEP_PX) / hw;
        let part = if t.abs() >= OUTSIDE_HALF_WIDTHS.0 {
            Some(3)
        } else if t.abs() <= MIDDLE_HALF_WIDTHS {
            Some(1)
        } else if (SHOULDER_HALF_WIDTHS.0..=SHOULDER_HALF_WIDTHS.1).contains(&t.abs()) {
            Some(if t < 0.0 { 0 } else { 2 })
        } else {
            None
        };
        if let Some(k) = part {
            sums[k] = (sums[k].0 + v, sums[k].1 + 1);
        }
    }
    if sums.iter().any(|s| s.1 == 0) {
        return None;
    }
    let mean = |k: usize| sums[k].0 / sums[k].1 as f64;
    let outside = mean(3);
    Some(SectionContrast {
        parts: [0, 1, 2].map(|k| mean(k) - outside),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bright vertical bar from x = 40.3 to 60.7 on a dark ground, 1-px ramps.
    fn bar() -> (Vec<u8>, usize, usize) {
        let (w, h) = (100, 40);
        let mut data = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let xf = x as f64;
                let cover =
                    ((xf + 0.5 - 40.3).clamp(0.0, 1.0)) * ((60.7 - xf + 0.5).clamp(0.0, 1.0));
                data[y * w + x] = (40.0 + 160.0 * cover) as u8;
            }
        }
        (data, w, h)
    }

    #[test]
    fn both_edges_of_a_bar_are_found_where_predicted_and_not_elsewhere() {
        let (data, w, h) = bar();
        let img = GreyView::new(&data, w, h, Default::default(), Default::default());
        let section = PredictedSection {
            centre_px: Vector2::new(50.0, 20.0),
            along: Vector2::new(0.0, 1.0),
            edges_px: [Vector2::new(61.0, 20.0), Vector2::new(40.0, 20.0)],
        };
        let p = probe_section(&img, &section, 2.0);
        assert_eq!(p.found(), 2);
        // The bar's edges at 40.3 and 60.7 (pixel x covers x ± 0.5), within 0.15 px:
        // a box-sampled step, found by its gradient peak.
        let xs: Vec<f64> = p
            .edges
            .iter()
            .map(|e| e.map_or(f64::NAN, |e| e.px.x))
            .collect();
        assert!((xs[0] - 60.7).abs() < 0.15, "{xs:?}");
        assert!((xs[1] - 40.3).abs() < 0.15, "{xs:?}");
        // Predicted 15 px to the side, nothing is within 2 px of the prediction.
        let off = PredictedSection {
            centre_px: Vector2::new(20.0, 20.0),
            edges_px: [Vector2::new(31.0, 20.0), Vector2::new(10.0, 20.0)],
            ..section
        };
        assert_eq!(probe_section(&img, &off, 2.0).found(), 0);
    }

    /// A bright disc of radius 12.3 px centred at (50.2, 40.4) on a dark ground,
    /// each pixel the disc's share of a 4 × 4 grid of samples over it.
    fn disc() -> (Vec<u8>, usize, usize) {
        let (w, h) = (100, 80);
        let (cx, cy, r) = (50.2, 40.4, 12.3);
        let mut data = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut inside = 0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let px = x as f64 - 0.375 + 0.25 * sx as f64;
                        let py = y as f64 - 0.375 + 0.25 * sy as f64;
                        inside += usize::from((px - cx).hypot(py - cy) <= r);
                    }
                }
                data[y * w + x] = (40.0 + 160.0 * inside as f64 / 16.0) as u8;
            }
        }
        (data, w, h)
    }

    #[test]
    fn a_discs_outline_is_found_across_it_wherever_it_is_probed() {
        let (data, w, h) = disc();
        let img = GreyView::new(&data, w, h, Default::default(), Default::default());
        let centre = Vector2::new(50.2, 40.4);
        for deg in [0.0f64, 37.0, 90.0, 161.0, 250.0] {
            let outward = Vector2::new(deg.to_radians().cos(), deg.to_radians().sin());
            // Predicted 0.8 px outside the outline: found on it, across it.
            let at = centre + outward * 13.1;
            let e = probe_edge(&img, at, outward, 1.5).expect("an edge");
            let r = (e.px - centre).norm();
            // Within 0.15 px of the radius (measured: 12.21–12.28 px; a curved
            // step's gradient peak and the shading correction read it a little
            // small), and moved along `outward` only.
            assert!((r - 12.3).abs() < 0.15, "{deg}°: radius {r}");
            assert!(((e.px - at).dot(&outward) - e.offset_px).abs() < 1e-9);
            // The tube lies inside: probed from inside out, the outline is not there.
            assert!(probe_edge(&img, at, -outward, 1.5).is_none(), "{deg}°");
        }
        // Nothing where the ground is flat.
        assert!(probe_edge(&img, Vector2::new(10.0, 10.0), Vector2::new(1.0, 0.0), 1.5).is_none());
    }

    /// A bright vertical bar from `x0` to `x1` (px) on a dark ground of 40.
    fn bar_from(x0: f64, x1: f64) -> Vec<u8> {
        let (w, h) = (100, 40);
        let mut data = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let xf = x as f64;
                let cover = ((xf + 0.5 - x0).clamp(0.0, 1.0)) * ((x1 - xf + 0.5).clamp(0.0, 1.0));
                data[y * w + x] = (40.0 + 160.0 * cover) as u8;
            }
        }
        data
    }

    #[test]
    fn a_tube_fills_its_sections_three_parts_and_a_thin_bar_only_the_middle() {
        let section = PredictedSection {
            centre_px: Vector2::new(50.0, 20.0),
            along: Vector2::new(0.0, 1.0),
            edges_px: [Vector2::new(60.0, 20.0), Vector2::new(40.0, 20.0)],
        };
        let tube = bar_from(40.0, 60.0);
        let img = GreyView::new(&tube, 100, 40, Default::default(), Default::default());
        let c = section_contrast(&img, &section).unwrap();
        // The bar is 160 above the ground everywhere inside it.
        for part in c.parts {
            assert!((part - 160.0).abs() < 1.0, "{c:?}");
        }
        // A bar a quarter of the width, on the axis: the middle (±2.5 px, its last
        // samples on the bar's blurred edges) mostly full, the shoulders (0.4–0.8
        // half-widths, 4–8 px off the axis) empty.
        let thin = bar_from(47.5, 52.5);
        let img = GreyView::new(&thin, 100, 40, Default::default(), Default::default());
        let c = section_contrast(&img, &section).unwrap();
        assert!(c.parts[1] > 120.0, "{c:?}");
        assert!(c.parts[0].abs() < 1.0 && c.parts[2].abs() < 1.0, "{c:?}");
    }
}

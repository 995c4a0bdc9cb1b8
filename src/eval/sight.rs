//! Where a measured tip lies off the true one as the stereo pair sees it: along the
//! left camera's line of sight (depth, which only the disparity measures) or across
//! it (what each image shows directly). A rig's depth resolution at the tip is the
//! image motion one millimetre along that line makes in the right view: on narrow
//! rigs a fifth of a pixel, so a millimetre of length error can be a tip read
//! 0.1 px off in each view. Gross errors mostly along the line of sight call for a
//! wider baseline or a closer rig; those across it for a better reading of the image.
//! The frames are also split by where the true tip points, away from the left
//! camera, across its line of sight or towards it: a bias of the end's reading that
//! depends on which side of the end face a camera sees shows as a mean length error
//! of one sign in one of them.

use super::accuracy::{is_gross, Distribution, Measurement};
use crate::model::{tip_pose, Configuration};
use crate::vision::rig::{Rig, View};
use nalgebra::Vector3;
use serde::Serialize;

/// A tip error counts as along the line of sight where it is at least this many
/// times as large along it as across it.
pub const ALONG_SIGHT_RATIO: f64 = 2.0;

/// A fitted tip against the true one (mm), split along and across the left
/// camera's ray to the true tip, and the rig's depth resolution there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipOffset {
    /// Signed: positive where the fitted tip lies farther from the left camera.
    pub along_mm: f64,
    pub across_mm: f64,
    /// Image motion in the right view (px) per millimetre along the left ray.
    pub right_px_per_mm: f64,
}

/// A tip heads away from (or towards) the left camera where its tangent's cosine
/// with the ray to it is above this (below its negative): within 37° of the ray.
pub const HEADING_COS: f64 = 0.8;

/// Where a true tip points as the left camera sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heading {
    Away,
    Across,
    Towards,
}

impl Heading {
    pub const ALL: [Heading; 3] = [Heading::Away, Heading::Across, Heading::Towards];

    /// The heading of a tip whose tangent has cosine `cos` with the left ray.
    pub fn of_cos(cos: f64) -> Heading {
        if cos > HEADING_COS {
            Heading::Away
        } else if cos < -HEADING_COS {
            Heading::Towards
        } else {
            Heading::Across
        }
    }

    pub fn as_str(&self) -> &'static str {
        match self {
            Heading::Away => "away",
            Heading::Across => "across",
            Heading::Towards => "towards",
        }
    }
}

/// One measured frame's [`TipOffset`], whether it is a gross error (more than 1° or
/// 1 mm off), its signed length error (mm, fitted − true) and its true tip's
/// [`Heading`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameSight {
    pub offset: TipOffset,
    pub gross: bool,
    pub length_error_mm: f64,
    pub heading: Heading,
}

/// The cosine between a tip's tangent and the left camera's ray to the tip: +1
/// where it points straight away from the camera. `None` where the rig has no
/// base pose.
pub fn heading_cos(rig: &Rig, tip_mm: &Vector3<f64>, tangent: &Vector3<f64>) -> Option<f64> {
    Some(tangent.try_normalize(1e-12)?.dot(&left_ray(rig, tip_mm)?))
}

/// The unit ray from the left camera's centre to `point_mm` (base frame); `None`
/// where the rig has no base pose.
fn left_ray(rig: &Rig, point_mm: &Vector3<f64>) -> Option<Vector3<f64>> {
    let left_centre = rig
        .cam_from_base(View::Left)
        .ok()?
        .inverse()
        .translation
        .vector;
    (point_mm - left_centre).try_normalize(1e-9)
}

/// [`TipOffset`] of two tip positions in the base frame; `None` where the rig has
/// no base pose or the tip does not project into the right view.
pub fn tip_offset(
    rig: &Rig,
    true_tip_mm: &Vector3<f64>,
    fitted_tip_mm: &Vector3<f64>,
) -> Option<TipOffset> {
    let ray = left_ray(rig, true_tip_mm)?;
    let e = fitted_tip_mm - true_tip_mm;
    let along_mm = e.dot(&ray);
    let here = rig.project_base(View::Right, true_tip_mm)?;
    let deeper = rig.project_base(View::Right, &(true_tip_mm + ray))?;
    Some(TipOffset {
        along_mm,
        across_mm: (e - ray * along_mm).norm(),
        right_px_per_mm: (deeper - here).norm(),
    })
}

/// Every frame's [`FrameSight`]: `None` where the frame is not measured or has no
/// truth.
pub fn frame_sights(
    rig: &Rig,
    truth: &[Option<Configuration>],
    results: &[Measurement],
) -> Vec<Option<FrameSight>> {
    truth
        .iter()
        .zip(results)
        .map(|(t, m)| {
            let t = t.as_ref()?;
            if !m.ok {
                return None;
            }
            let fitted =
                Configuration::from_degrees(m.theta_deg?, m.phi_deg.unwrap_or(0.0), m.length_mm?);
            let (tip_mm, tangent) = tip_pose(t);
            Some(FrameSight {
                offset: tip_offset(rig, &tip_mm, &tip_pose(&fitted).0)?,
                gross: is_gross(
                    (m.theta_deg? - t.theta_deg()).abs(),
                    (m.length_mm? - t.length_mm).abs(),
                ),
                length_error_mm: m.length_mm? - t.length_mm,
                heading: Heading::of_cos(heading_cos(rig, &tip_mm, &tangent)?),
            })
        })
        .collect()
}

/// The tip errors of a set of frames as the stereo pair sees them.
#[derive(Debug, Default, Clone, Serialize)]
pub struct TipSight {
    /// Measured frames with a truth.
    pub frames: usize,
    /// |Error| of the tip along and across the left camera's line of sight (mm).
    pub along_sight_mm: Distribution,
    pub across_sight_mm: Distribution,
    /// Gross errors whose tip is off mostly along the line of sight
    /// ([`ALONG_SIGHT_RATIO`]).
    pub gross_along_sight: usize,
    /// The rig's depth resolution at the true tips: right-view px per mm along the
    /// left ray.
    pub right_px_per_mm: Distribution,
    /// The frames by where their true tips point ([`Heading`]), away first.
    pub by_heading: Vec<HeadingShare>,
}

/// The frames of one [`Heading`]: how many, how many are gross errors, and their
/// mean signed length error (a bias, where it stands out from the others').
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct HeadingShare {
    pub heading: &'static str,
    pub frames: usize,
    pub gross: usize,
    /// Mean of fitted − true length (mm); `None` without frames.
    pub mean_length_error_mm: Option<f64>,
}

impl TipSight {
    /// One line for a report: the distributions, how many of the `gross` errors lie
    /// along the line of sight, and the rig's depth resolution.
    pub fn describe(&self, gross: usize) -> String {
        format!(
            "tips off along the left camera's line of sight: median {:.2} / p95 {:.2} mm, across it {:.2} / {:.2} mm; {} of {gross} gross errors along it (≥ {ALONG_SIGHT_RATIO:.0}× as far as across); depth resolution at the tips: median {:.2} px/mm (p95 {:.2}, max {:.2})",
            self.along_sight_mm.median,
            self.along_sight_mm.p95,
            self.across_sight_mm.median,
            self.across_sight_mm.p95,
            self.gross_along_sight,
            self.right_px_per_mm.median,
            self.right_px_per_mm.p95,
            self.right_px_per_mm.max,
        )
    }

    /// A second line for a report: the frames by where their true tips point.
    pub fn describe_headings(&self) -> String {
        let parts: Vec<String> = self
            .by_heading
            .iter()
            .map(|h| {
                let bias = h
                    .mean_length_error_mm
                    .map_or(String::new(), |e| format!(", Lc error mean {e:+.2} mm"));
                format!("{} {} frames, {} gross{bias}", h.heading, h.frames, h.gross)
            })
            .collect();
        format!(
            "tips heading away from the left camera, across its line of sight, towards it (cos to the ray beyond ±{HEADING_COS}): {}",
            parts.join("; ")
        )
    }

    pub fn of(frames: &[Option<FrameSight>]) -> TipSight {
        let f: Vec<&FrameSight> = frames.iter().flatten().collect();
        let pick = |g: &dyn Fn(&TipOffset) -> f64| {
            Distribution::of(&mut f.iter().map(|s| g(&s.offset)).collect::<Vec<_>>())
        };
        let along_sight = |o: &TipOffset| o.along_mm.abs() >= ALONG_SIGHT_RATIO * o.across_mm;
        TipSight {
            frames: f.len(),
            along_sight_mm: pick(&|o| o.along_mm.abs()),
            across_sight_mm: pick(&|o| o.across_mm),
            right_px_per_mm: pick(&|o| o.right_px_per_mm),
            gross_along_sight: f
                .iter()
                .filter(|s| s.gross && along_sight(&s.offset))
                .count(),
            by_heading: Heading::ALL
                .iter()
                .map(|h| {
                    let of: Vec<&&FrameSight> = f.iter().filter(|s| s.heading == *h).collect();
                    HeadingShare {
                        heading: h.as_str(),
                        frames: of.len(),
                        gross: of.iter().filter(|s| s.gross).count(),
                        mean_length_error_mm: (!of.is_empty()).then(|| {
                            of.iter().map(|s| s.length_error_mm).sum::<f64>() / of.len() as f64
                        }),
                    }
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::twin::rigs::RigSpec;

    fn parallel_rig() -> Rig {
        RigSpec {
            dist_left: [0.0; 5],
            dist_right: [0.0; 5],
            ..RigSpec::default()
        }
        .build()
    }

    /// The left camera's unit ray to `tip`, computed from the camera's centre, and
    /// a unit direction across it.
    fn ray_and_side(rig: &Rig, tip: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let centre = rig
            .cam_from_base(View::Left)
            .unwrap()
            .inverse()
            .translation
            .vector;
        let ray = (tip - centre).normalize();
        (ray, ray.cross(&Vector3::z()).normalize())
    }

    #[test]
    fn a_tip_moved_along_the_ray_is_off_along_the_line_of_sight_only() {
        let rig = parallel_rig();
        let tip = Vector3::new(10.0, 5.0, 120.0);
        let (ray, side) = ray_and_side(&rig, &tip);
        let o = tip_offset(&rig, &tip, &(tip + ray * 3.0 + side * 0.5)).unwrap();
        assert!((o.along_mm - 3.0).abs() < 1e-9, "{o:?}");
        assert!((o.across_mm - 0.5).abs() < 1e-9, "{o:?}");
        let o = tip_offset(&rig, &tip, &(tip - ray * 2.0)).unwrap();
        assert!((o.along_mm + 2.0).abs() < 1e-9, "{o:?}");
    }

    #[test]
    fn the_depth_resolution_is_the_disparity_per_millimetre_of_a_parallel_pair() {
        // Cameras 60 mm apart at 400 mm, f = 800 px, aiming at the point: the
        // disparity changes by f·B/Z² per mm of depth, 0.30 px/mm; the pair's toe-in
        // (4.3° each) and the right camera's 0.1 % longer fy move it by under 1 %.
        let rig = parallel_rig();
        let tip = Vector3::new(0.0, 0.0, 85.0);
        let px_per_mm = tip_offset(&rig, &tip, &tip).unwrap().right_px_per_mm;
        let expected = 800.0 * 60.0 / (400.0f64 * 400.0);
        assert!(
            (px_per_mm / expected - 1.0).abs() < 0.015,
            "{px_per_mm} px/mm, expected {expected}"
        );
    }

    #[test]
    fn gross_errors_along_the_line_of_sight_are_counted_apart() {
        let s = |along_mm: f64, across_mm: f64, gross: bool| {
            Some(FrameSight {
                offset: TipOffset {
                    along_mm,
                    across_mm,
                    right_px_per_mm: 0.3,
                },
                gross,
                length_error_mm: along_mm,
                heading: Heading::Across,
            })
        };
        let t = TipSight::of(&[
            s(-2.5, 0.4, true),
            s(1.2, 0.9, true),
            s(3.0, 0.1, false),
            None,
        ]);
        assert_eq!(t.frames, 3);
        assert_eq!(t.gross_along_sight, 1);
        assert!((t.along_sight_mm.max - 3.0).abs() < 1e-12);
    }

    #[test]
    fn a_tip_along_the_ray_heads_away_and_one_against_it_towards() {
        let rig = parallel_rig();
        let tip = Vector3::new(10.0, 5.0, 120.0);
        let (ray, side) = ray_and_side(&rig, &tip);
        let cos = |t: Vector3<f64>| heading_cos(&rig, &tip, &t).unwrap();
        assert!((cos(ray * 2.0) - 1.0).abs() < 1e-12);
        assert!((cos(-ray) + 1.0).abs() < 1e-12);
        assert!(cos(side).abs() < 1e-12);
        // 30° off the ray: cos 0.866 is away; 45°: 0.707 is across.
        let turned = |deg: f64| {
            let a = deg.to_radians();
            ray * a.cos() + side * a.sin()
        };
        assert_eq!(Heading::of_cos(cos(turned(30.0))), Heading::Away);
        assert_eq!(Heading::of_cos(cos(turned(45.0))), Heading::Across);
        assert_eq!(Heading::of_cos(cos(turned(150.0))), Heading::Towards);
    }

    #[test]
    fn frames_are_counted_by_heading_with_their_mean_length_error() {
        let s = |heading: Heading, length_error_mm: f64| {
            Some(FrameSight {
                offset: TipOffset {
                    along_mm: length_error_mm,
                    across_mm: 0.1,
                    right_px_per_mm: 0.3,
                },
                gross: length_error_mm.abs() > 1.0,
                length_error_mm,
                heading,
            })
        };
        let t = TipSight::of(&[
            s(Heading::Away, -1.5),
            s(Heading::Away, -0.3),
            s(Heading::Across, 0.2),
            s(Heading::Across, -0.2),
            s(Heading::Across, 0.3),
            None,
        ]);
        let by: Vec<(&str, usize, usize)> = t
            .by_heading
            .iter()
            .map(|h| (h.heading, h.frames, h.gross))
            .collect();
        assert_eq!(
            by,
            vec![("away", 2, 1), ("across", 3, 0), ("towards", 0, 0)]
        );
        let mean = |k: usize| t.by_heading[k].mean_length_error_mm;
        assert!((mean(0).unwrap() + 0.9).abs() < 1e-12, "{:?}", mean(0));
        assert!((mean(1).unwrap() - 0.1).abs() < 1e-12, "{:?}", mean(1));
        assert_eq!(mean(2), None);
        assert!(t
            .describe_headings()
            .contains("away 2 frames, 1 gross, Lc error mean -0.90 mm"));
    }
}

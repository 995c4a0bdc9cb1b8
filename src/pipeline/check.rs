//! The fitted shape checked against both images, independently of what the fit
//! used: the silhouette it predicts must have its edges where it puts them along
//! the whole body, and past its end there must not be more tube. A fit that latched
//! onto clutter, or took a shading band or a highlight for the end, fails one of the
//! two even when its residuals (on the edges it chose) are small.

use super::Pipeline;
use crate::model::{arc_frame, arc_point, Configuration};
use crate::vision::centreline::{
    probe_section, section_contrast, GreyView, PredictedSection, SectionContrast,
};
use crate::vision::rig::{Pose, PoseExt, View};
use nalgebra::{Vector2, Vector3};
use serde::Serialize;

/// Body stations probed per view.
const BODY_STATIONS: usize = 16;
/// The body probed ends this many tube radii before the end (closer, the end face's
/// outline may stand out of the body's silhouette) …
const BODY_END_RADII: f64 = 0.5;
/// … and is probed densely (every `NEAR_END_STEP_PX`) over the radii before that.
const NEAR_END_RADII: f64 = 3.0;
const NEAR_END_STEP_PX: f64 = 3.0;
const MAX_NEAR_END_STATIONS: usize = 16;
/// An edge counts as present within this distance of its predicted place: a good
/// fit's edges lie within ≈ 0.5 px of it; a shape 1 mm off moves them ≈ 2 px.
const EDGE_TOL_PX: f64 = 1.5;
/// … or this fraction of the tube's width, whichever is more (a wide tube's dim limb
/// is less sharp).
const EDGE_TOL_WIDTHS: f64 = 0.06;
/// Past the end, cross-sections are probed from this far beyond the far rim (tube
/// widths) to this far, at most `BEYOND_STATIONS` of them, half a radius apart.
const PAIRS_BEYOND: BeyondRange = BeyondRange {
    from_widths: 0.5,
    to_widths: 2.5,
    step_radii: 0.5,
};
const BEYOND_STATIONS: usize = 5;
/// The contrast past the end is read from closer (the rim's blur is behind, a tube
/// going on is not), in smaller steps.
const CONTRAST_BEYOND: BeyondRange = BeyondRange {
    from_widths: 0.25,
    to_widths: 1.0,
    step_radii: 0.25,
};
/// The limbs past the end are probed every this many px, up to this many tube
/// widths past the far rim.
const LIMB_STEP_PX: f64 = 2.0;
const LIMB_REACH_WIDTHS: f64 = 3.0;
/// The tube goes on past an end when both views' limbs run on this far past its
/// far rim (tube widths): past a true end they stop within 0.1 widths (the face's
/// outline stays within the edge tolerance of the limbs for a little way); past a
/// shaded stretch read as the end, they ran on 0.2–1.9 widths on the eval's looks.
const LIMBS_RUN_ON_WIDTHS: f64 = 0.15;
/// A fitted end overshoots a view's tube where its limbs stop more than this short
/// of it (tube widths), the run-on's tolerance the other way: a true end's limbs
/// fade within the blur of it.
pub(super) const LIMBS_SHORT_WIDTHS: f64 = LIMBS_RUN_ON_WIDTHS;
/// One view alone shows the tube going on past the fitted end when its limbs run on
/// this far past the far rim (tube widths) and a station past it has both edges at
/// their places: the other view's end was then read where the tube fades or where
/// clutter crosses it. Over seven tuning seeds (13 681 `ok` frames, true base) such
/// frames were 6, 5 of them gross errors (9–26 mm short, three outside 3 SD).
const LIMBS_RUN_ON_ALONE_WIDTHS: f64 = 0.5;
const BEYOND_PAIRS_ALONE: usize = 1;
/// Steps along the continued arc reach this many radii at most.
const MAX_BEYOND_RADII: f64 = 8.0;

/// The tube goes on past an end where its contrast just past the far rim is more
/// than this share of the body's: background past a true end reads 0 ± 0.04 on the
/// twin's looks, a tube whose last 8 mm are shaded dim 0.3, a bright blob of
/// clutter under a true end up to 0.23 in its dimmest part. Not a contradiction of
/// its own (the blob), only a judge between the ends' looks.
const MAX_BEYOND_CONTRAST: f64 = 0.2;
/// The body's contrast is read this many radii before the end (clear of the end
/// face) …
const BODY_CONTRAST_RADII: [f64; 4] = [1.0, 1.7, 2.4, 3.1];
/// … and must be at least this (grey levels) to compare with.
const MIN_BODY_CONTRAST: f64 = 2.0;
/// A view fails the check when more tube than this (in stations with both edges at
/// their places, past the fitted end) continues the fitted one …
const MAX_BEYOND_PAIRS: usize = 2;
/// … or when its body has a run without either edge longer than this many tube
/// widths (and at least `MIN_GAP_PX`) …
const MAX_GAP_WIDTHS: f64 = 1.5;
const MIN_GAP_PX: f64 = 10.0;
/// … or less than this share of its predicted edges at their places. A fit whose
/// limbs are where the images have them finds nearly all; one limb lost against its
/// background (a brighter ground, a dark limb) leaves half. Below half, over seven
/// tuning seeds (13 681 `ok` frames, true base), 10 of 12 frames were gross errors
/// (θ 0.5–63° off, Lc up to 20 mm), the other two within 0.9 mm.
const MIN_SUPPORT: f64 = 0.5;
/// … or when the run without edges reaching its fitted end is longer than this many
/// widths (at least `MIN_END_GAP_PX`).
const MAX_END_GAP_WIDTHS: f64 = 0.5;
const MIN_END_GAP_PX: f64 = 6.0;

/// What one view shows of the fitted shape.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct ViewCheck {
    /// Share of the body's predicted edges found at their places (0–1).
    pub support: f64,
    /// Longest run of body stations with neither edge present and edges after it
    /// (px along the axis).
    pub longest_gap_px: f64,
    /// The run without edges that reaches the fitted end (px): the fit runs on past
    /// the tube's end.
    pub end_gap_px: f64,
    /// Stations past the fitted end where the tube's two edges continue.
    pub beyond_pairs: usize,
    /// How far past the fitted far rim (tube widths at the end, along the axis) the
    /// silhouette's limbs run on, at least one of the two at its predicted place: a
    /// tube going on past a shaded stretch taken for its end keeps a limb even where
    /// its middle is dim.
    pub limbs_past_end_widths: f64,
    /// How far short of the fitted end (tube widths, along the axis) the limbs
    /// stop, looked for from a width before it: a fit carried past this view's
    /// tube by the other view's end (clutter continuing the tube there) leaves the
    /// last stretch without limbs, closer to the end than the body's stations look.
    pub limbs_short_of_end_widths: f64,
    /// Body stations inside the image.
    pub stations: usize,
    /// This view traced an end of its own that the fit overruled (the other view's
    /// end decided the length): an edgeless run before the fitted end then says the
    /// fit ran on past this view's tube. In a view that found no end, or whose end
    /// the fit used, such a run is a dim or foreshortened end.
    pub own_end_overruled: bool,
}

impl ViewCheck {
    /// The view shows the tube going on past the fitted end by itself
    /// ([`LIMBS_RUN_ON_ALONE_WIDTHS`]), whatever the other view shows.
    pub fn goes_on_alone(&self) -> bool {
        self.stations > 0
            && self.beyond_pairs >= BEYOND_PAIRS_ALONE
            && self.limbs_past_end_widths >= LIMBS_RUN_ON_ALONE_WIDTHS
    }

    /// The view contradicts the shape.
    pub fn contradicts(&self, width_px: f64) -> bool {
        self.stations >= BODY_STATIONS / 2
            && (self.beyond_pairs > MAX_BEYOND_PAIRS
                || self.support < MIN_SUPPORT
                || (self.own_end_overruled
                    && self.end_gap_px > (MAX_END_GAP_WIDTHS * width_px).max(MIN_END_GAP_PX))
                || self.longest_gap_px > (MAX_GAP_WIDTHS * width_px).max(MIN_GAP_PX))
    }
}

/// Both views' checks and each view's tube width near the base (px).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct ImageCheck {
    pub views: [ViewCheck; 2],
    #[serde(skip)]
    pub width_px: [f64; 2],
}

impl ImageCheck {
    pub fn consistent(&self) -> bool {
        let limbs_run_on = self
            .views
            .iter()
            .all(|v| v.stations > 0 && v.limbs_past_end_widths > LIMBS_RUN_ON_WIDTHS);
        let one_view_goes_on = self.views.iter().any(ViewCheck::goes_on_alone);
        !limbs_run_on
            && !one_view_goes_on
            && !self
                .views
                .iter()
                .zip(&self.width_px)
                .any(|(v, w)| v.contradicts(*w))
    }

    /// How far (mm along the tube, from tube widths by `diameter_mm`) the end may
    /// lie from the fitted one by what the images show there, which the fit's SD
    /// knows nothing of: the longest run without edges reaching the fitted end in
    /// either view (the end can lie anywhere along it), and the limbs' run past the
    /// end in a view whose partner read no end of its own (`tip_seen`), so cannot
    /// say the tube stops there. On the tuning seeds, `ok` frames with an end run
    /// of 6 px or more were gross errors in 12 of 22, frames with such a limb run
    /// in 6 of 9 (3.3 % of the others).
    pub fn end_uncertainty_mm(&self, diameter_mm: f64, tip_seen: [bool; 2]) -> f64 {
        (0..2)
            .map(|k| {
                let v = &self.views[k];
                let limbs = if tip_seen[1 - k] || v.limbs_past_end_widths <= LIMBS_RUN_ON_WIDTHS {
                    0.0
                } else {
                    v.limbs_past_end_widths
                };
                let gap = v.end_gap_px / self.width_px[k].max(1.0);
                gap.max(limbs) * diameter_mm
            })
            .fold(0.0, f64::max)
    }
}

/// Where past the fitted end cross-sections are taken: from and to (tube widths
/// past the far rim, in the image), in steps along the continued arc (radii).
#[derive(Debug, Clone, Copy)]
struct BeyondRange {
    from_widths: f64,
    to_widths: f64,
    step_radii: f64,
}

/// The image's scale at a fitted end ([`Pipeline::end_scale`]).
struct EndScale {
    px_per_mm: f64,
    width_px: f64,
}

/// A view's camera pose (camera from base) and its centre in the base frame,
/// computed once per frame rather than at every cross-section.
struct Eye {
    pose: Pose,
    centre_base: Vector3<f64>,
}

impl Eye {
    fn new(pose: Pose) -> Self {
        Eye {
            pose,
            centre_base: pose.inverse().translation.vector,
        }
    }
}

impl Pipeline {
    /// Both views' eyes, in view order; `None` without a base frame.
    fn eyes(&self) -> Option<[Eye; 2]> {
        self.poses().map(|p| p.map(Eye::new))
    }

    /// Whether either view shows the tube going on past the end of `q`
    /// ([`MAX_BEYOND_CONTRAST`] of its body's contrast just past the far rim).
    pub(super) fn tube_beyond_end(&self, views: &[GreyView; 2], q: &Configuration) -> bool {
        let Some(eyes) = self.eyes() else {
            return false;
        };
        View::BOTH.into_iter().any(|view| {
            let (k, eye) = (view.index(), &eyes[view.index()]);
            self.beyond_sections(view, eye, q, CONTRAST_BEYOND)
                .and_then(|s| self.beyond_contrast(&views[k], view, eye, q, &s))
                .is_some_and(|c| c > MAX_BEYOND_CONTRAST)
        })
    }

    /// Checks `q` against both images (see the module's note).
    pub(super) fn check_against_images(
        &self,
        views: [GreyView; 2],
        q: &Configuration,
        overruled: [bool; 2],
    ) -> Option<ImageCheck> {
        let eyes = self.eyes()?;
        let mut out = [ViewCheck {
            support: 0.0,
            longest_gap_px: 0.0,
            end_gap_px: 0.0,
            beyond_pairs: 0,
            limbs_past_end_widths: 0.0,
            limbs_short_of_end_widths: 0.0,
            stations: 0,
            own_end_overruled: false,
        }; 2];
        let mut widths = [0.0; 2];
        for view in View::BOTH {
            let k = view.index();
            widths[k] = self.starts[k].width_px;
            out[k] = ViewCheck {
                own_end_overruled: overruled[k],
                ..self.check_view(&views[k], view, &eyes[k], q)?
            };
        }
        Some(ImageCheck {
            views: out,
            width_px: widths,
        })
    }

    fn check_view(
        &self,
        img: &GreyView,
        view: View,
        eye: &Eye,
        q: &Configuration,
    ) -> Option<ViewCheck> {
        let r_mm = self.model.robot().outer_radius_mm;
        let s0 = self.start_s_mm;
        let s_end = q.length_mm - BODY_END_RADII * r_mm;
        let s_near = (q.length_mm - NEAR_END_RADII * r_mm).max(s0);
        // Stations: evenly along the body, then every ≈ 3 px over the last radii, where
        // a fit that ran on past the tube's end (along clutter in the other view)
        // has nothing to show.
        let mut arc: Vec<f64> = Vec::with_capacity(BODY_STATIONS + MAX_NEAR_END_STATIONS);
        if s_near > s0 {
            arc.extend(
                (0..BODY_STATIONS).map(|i| s0 + (s_near - s0) * i as f64 / BODY_STATIONS as f64),
            );
        }
        if s_end > s_near {
            let a = self.section(view, eye, q, s_near);
            let b = self.section(view, eye, q, s_end);
            let px = a
                .zip(b)
                .map_or(0.0, |(a, b)| (a.centre_px - b.centre_px).norm());
            let n = ((px / NEAR_END_STEP_PX) as usize).clamp(2, MAX_NEAR_END_STATIONS);
            arc.extend((0..=n).map(|i| s_near + (s_end - s_near) * i as f64 / n as f64));
        }
        let mut found = 0usize;
        let mut stations = 0usize;
        let (mut gap, mut longest) = (0.0f64, 0.0f64);
        let mut last: Option<Vector2<f64>> = None;
        for s in arc {
            let Some(sec) = self.section(view, eye, q, s) else {
                continue;
            };
            let w = (sec.edges_px[0] - sec.edges_px[1]).norm();
            let tol = EDGE_TOL_PX.max(EDGE_TOL_WIDTHS * w);
            let p = probe_section(img, &sec, tol);
            if p.outside {
                last = None;
                gap = 0.0;
                continue;
            }
            stations += 1;
            // Where neither edge shows, both may show reversed: the tube passing
            // before something brighter than itself (a blob of clutter, a lit
            // patch). Only the pair counts: one reversed edge is any clutter's.
            let present = match p.found() {
                0 if probe_section(&img.reversed(), &sec, tol).found() == 2 => 2,
                n => n,
            };
            found += present;
            let step = last.map_or(0.0, |l| (sec.centre_px - l).norm());
            last = Some(sec.centre_px);
            // A run counts for the body when tube follows it; the run reaching the
            // end is the end's (below).
            if present == 0 {
                gap += step;
            } else {
                longest = longest.max(gap);
                gap = 0.0;
            }
        }
        let beyond = self
            .beyond_sections(view, eye, q, PAIRS_BEYOND)
            .unwrap_or_default();
        let beyond_pairs = self.beyond_pairs(img, &beyond);
        let limbs_past_end_widths = self.limbs_past_end(img, view, eye, q).unwrap_or(0.0);
        let limbs_short_of_end_widths = self.limbs_short_of_end(img, view, eye, q).unwrap_or(0.0);
        Some(ViewCheck {
            support: if stations > 0 {
                found as f64 / (2 * stations) as f64
            } else {
                1.0
            },
            longest_gap_px: longest,
            end_gap_px: gap,
            beyond_pairs,
            limbs_past_end_widths,
            limbs_short_of_end_widths,
            stations,
            own_end_overruled: false,
        })
    }

    /// The scale of the image at the fitted end: px per mm along the arc, over the
    /// radius on the side `towards` says (+1 past the end, −1 before it), and the
    /// tube's width there; `None` where the end is seen too foreshortened (under
    /// 0.2 px/mm) or narrow (2 px) to look along.
    fn end_scale(
        &self,
        view: View,
        eye: &Eye,
        q: &Configuration,
        towards: f64,
    ) -> Option<EndScale> {
        let r_mm = self.model.robot().outer_radius_mm;
        let here = self.section(view, eye, q, q.length_mm)?;
        let other = self.section(view, eye, q, q.length_mm + towards * r_mm)?;
        let px_per_mm = (other.centre_px - here.centre_px).norm() / r_mm;
        let width_px = (here.edges_px[0] - here.edges_px[1]).norm();
        (px_per_mm >= 0.2 && width_px >= 2.0).then_some(EndScale {
            px_per_mm,
            width_px,
        })
    }

    /// How far before the fitted end (tube widths, along the axis) the nearest limb
    /// at its predicted place lies, looked for back from the end in steps of ≈ 2 px
    /// over a width: a true end's limbs reach it but for the blur, and a fit carried
    /// past this view's tube has none on the stretch it overshot. Looking back, a
    /// crossing whose ground passes through the tube's grey (a bright bar across a
    /// dark ground) hides nothing of the stretch after it. The whole width where
    /// none is found; `None` where the end lies outside the image or is seen too
    /// foreshortened or narrow to tell.
    fn limbs_short_of_end(
        &self,
        img: &GreyView,
        view: View,
        eye: &Eye,
        q: &Configuration,
    ) -> Option<f64> {
        let EndScale {
            px_per_mm,
            width_px: w,
        } = self.end_scale(view, eye, q, -1.0)?;
        let step_mm = LIMB_STEP_PX / px_per_mm;
        let steps = (w / LIMB_STEP_PX).ceil() as usize;
        let tol = EDGE_TOL_PX.max(EDGE_TOL_WIDTHS * w);
        for j in 0..=steps {
            let sec = self.section(view, eye, q, q.length_mm - step_mm * j as f64)?;
            let p = probe_section(img, &sec, tol);
            if p.outside {
                return None;
            }
            // Both limbs reversed: the tube before something brighter than itself.
            if p.found() > 0 || probe_section(&img.reversed(), &sec, tol).found() == 2 {
                return Some(j as f64 * LIMB_STEP_PX / w);
            }
        }
        Some(steps as f64 * LIMB_STEP_PX / w)
    }

    /// Whether both views show the limbs running on past the end of `q`
    /// ([`LIMBS_RUN_ON_WIDTHS`]): more tube there, whatever its middle shows.
    pub(super) fn limbs_run_on(&self, views: &[GreyView; 2], q: &Configuration) -> bool {
        self.in_both_views_over(views, q, LIMBS_RUN_ON_WIDTHS, Self::limbs_past_end)
    }

    /// Both views' limbs stop short of the fitted end by more than
    /// [`LIMBS_SHORT_WIDTHS`]: the fit runs on past the tube in both images.
    pub(super) fn limbs_stop_short(&self, views: &[GreyView; 2], q: &Configuration) -> bool {
        self.in_both_views_over(views, q, LIMBS_SHORT_WIDTHS, Self::limbs_short_of_end)
    }

    /// Whether `widths_at` (tube widths, read in one view at the end of `q`) is over
    /// `tol_widths` in both views.
    fn in_both_views_over(
        &self,
        views: &[GreyView; 2],
        q: &Configuration,
        tol_widths: f64,
        widths_at: impl Fn(&Self, &GreyView, View, &Eye, &Configuration) -> Option<f64>,
    ) -> bool {
        let Some(eyes) = self.eyes() else {
            return false;
        };
        View::BOTH.into_iter().all(|view| {
            let k = view.index();
            widths_at(self, &views[k], view, &eyes[k], q).is_some_and(|w| w > tol_widths)
        })
    }

    /// How far past the fitted far rim (tube widths, along the axis) the arc
    /// continued past the end has a limb at its predicted place, station after
    /// station ≈ 2 px apart (one station without either limb allowed in the run).
    fn limbs_past_end(
        &self,
        img: &GreyView,
        view: View,
        eye: &Eye,
        q: &Configuration,
    ) -> Option<f64> {
        let g = self.tip_geometry(q, view, &eye.pose)?;
        let far = g.centre_px + g.along * g.beyond_px;
        let EndScale {
            px_per_mm,
            width_px: w,
        } = self.end_scale(view, eye, q, 1.0)?;
        let step_mm = LIMB_STEP_PX / px_per_mm;
        let reach_px = LIMB_REACH_WIDTHS * w;
        let (mut last, mut misses) = (f64::NEG_INFINITY, 0);
        // The continued arc may curl back: its stations are counted, not only its reach.
        let max_steps = 2 * (reach_px / LIMB_STEP_PX) as usize + 4;
        for j in 0..max_steps {
            let s = q.length_mm + step_mm * j as f64;
            let Some(sec) = self.section(view, eye, q, s) else {
                break;
            };
            let past = (sec.centre_px - far).dot(&g.along);
            if past > reach_px {
                break;
            }
            let p = probe_section(img, &sec, EDGE_TOL_PX.max(EDGE_TOL_WIDTHS * w));
            if p.outside {
                break;
            }
            if p.found() > 0 {
                last = past;
                misses = 0;
            } else {
                misses += 1;
                if misses > 1 {
                    break;
                }
            }
        }
        last.is_finite().then_some(last / w)
    }

    /// Cross-sections of the arc continued past the fitted end (which a longer tube
    /// would fill) where both edges of a tube are found at their places.
    fn beyond_pairs(&self, img: &GreyView, sections: &[PredictedSection]) -> usize {
        let mut pairs = 0;
        for sec in sections {
            let w = (sec.edges_px[0] - sec.edges_px[1]).norm();
            let p = probe_section(img, sec, EDGE_TOL_PX.max(EDGE_TOL_WIDTHS * w));
            if p.outside {
                break;
            }
            pairs += usize::from(p.found() == 2);
        }
        pairs
    }

    /// The tube's contrast past the fitted end over its contrast on the body just
    /// before it: a region test that needs no edge. A tube that goes on past the
    /// fitted end, however dim (a shaded stretch, a low-contrast look), keeps a share
    /// of its contrast there; background beyond a true end has none, whatever its
    /// level. `None` where the body shows no contrast to compare with.
    fn beyond_contrast(
        &self,
        img: &GreyView,
        view: View,
        eye: &Eye,
        q: &Configuration,
        sections: &[PredictedSection],
    ) -> Option<f64> {
        let r_mm = self.model.robot().outer_radius_mm;
        let mean = |v: Vec<SectionContrast>| {
            (!v.is_empty()).then(|| {
                [0, 1, 2].map(|k| v.iter().map(|c| c.parts[k]).sum::<f64>() / v.len() as f64)
            })
        };
        let body = mean(
            BODY_CONTRAST_RADII
                .iter()
                .filter_map(|k| self.section(view, eye, q, q.length_mm - k * r_mm))
                .filter_map(|sec| section_contrast(img, &sec))
                .collect(),
        )?;
        let beyond = mean(
            sections
                .iter()
                .filter_map(|sec| section_contrast(img, sec))
                .collect(),
        )?;
        // The part the tube would fill least decides.
        (0..3)
            .filter(|k| body[*k] > MIN_BODY_CONTRAST)
            .map(|k| beyond[k] / body[k])
            .min_by(f64::total_cmp)
    }

    /// The predicted cross-sections of the arc continued past the fitted end, in
    /// `range` past the far rim (past a cap, not past the bending section: the cap is
    /// a tube too), at most [`BEYOND_STATIONS`].
    fn beyond_sections(
        &self,
        view: View,
        eye: &Eye,
        q: &Configuration,
        range: BeyondRange,
    ) -> Option<Vec<PredictedSection>> {
        let g = self.tip_geometry(q, view, &eye.pose)?;
        let r_mm = self.model.robot().outer_radius_mm;
        let cap_mm = self.model.robot().tip_cap_mm.unwrap_or(0.0);
        let far = if cap_mm > 0.0 {
            self.rig
                .camera(view)
                .project(&eye.pose.apply(&arc_point(q, q.length_mm + cap_mm)))?
                + g.along * g.beyond_px
        } else {
            g.centre_px + g.along * g.beyond_px
        };
        let mut out = Vec::with_capacity(BEYOND_STATIONS);
        // Steps of half a radius along the continued arc, kept where they project
        // between the two distances past the far rim.
        let steps = (MAX_BEYOND_RADII / range.step_radii) as usize;
        for j in 1..=steps {
            if out.len() == BEYOND_STATIONS {
                break;
            }
            let s = q.length_mm + cap_mm + range.step_radii * r_mm * j as f64;
            let Some(sec) = self.section(view, eye, q, s) else {
                break;
            };
            let w = (sec.edges_px[0] - sec.edges_px[1]).norm();
            let past = (sec.centre_px - far).dot(&g.along);
            if past < range.from_widths * w {
                continue;
            }
            if past > range.to_widths * w {
                break;
            }
            out.push(sec);
        }
        Some(out)
    }

    /// The tube's predicted cross-section at arc length `s_mm` of `q` in `view`:
    /// the projected axis point and the silhouette points ± r across the viewing ray
    /// (as the image model predicts them).
    fn section(
        &self,
        view: View,
        eye: &Eye,
        q: &Configuration,
        s_mm: f64,
    ) -> Option<PredictedSection> {
        let (pose, centre_base) = (&eye.pose, eye.centre_base);
        let cam = self.rig.camera(view);
        let r_mm = self.model.robot().outer_radius_mm;
        let f = arc_frame(q, s_mm);
        let u = f
            .tangent
            .cross(&(f.point_mm - centre_base))
            .try_normalize(1e-12)?;
        let c = cam.project(&pose.apply(&f.point_mm))?;
        let ahead = cam.project(&pose.apply(&(f.point_mm + f.tangent * r_mm)))?;
        let a = cam.project(&pose.apply(&(f.point_mm + u * r_mm)))?;
        let b = cam.project(&pose.apply(&(f.point_mm - u * r_mm)))?;
        let along = (ahead - c).try_normalize(1e-9)?;
        Some(PredictedSection {
            centre_px: c,
            along,
            edges_px: [a, b],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(end_gap_px: f64, limbs_past_end_widths: f64) -> ViewCheck {
        ViewCheck {
            support: 1.0,
            longest_gap_px: 0.0,
            end_gap_px,
            beyond_pairs: 0,
            limbs_past_end_widths,
            limbs_short_of_end_widths: 0.0,
            stations: BODY_STATIONS,
            own_end_overruled: false,
        }
    }

    #[test]
    fn the_end_uncertainty_is_the_longer_views_end_gap_or_unanswered_limb_run() {
        // A 13 px run on a 26 px wide tube is half a width: 6 mm of a 12 mm tube;
        // the other view's 4 px run on 20 px a fifth, 2.4 mm.
        let c = |a: f64, wa: f64, b: f64, wb: f64| ImageCheck {
            views: [view(a, 0.0), view(b, 0.0)],
            width_px: [wa, wb],
        };
        let both = [true, true];
        assert!((c(13.0, 26.0, 4.0, 20.0).end_uncertainty_mm(12.0, both) - 6.0).abs() < 1e-12);
        assert!((c(4.0, 20.0, 13.0, 26.0).end_uncertainty_mm(12.0, both) - 6.0).abs() < 1e-12);
        assert!((c(0.0, 20.0, 4.0, 20.0).end_uncertainty_mm(12.0, both) - 2.4).abs() < 1e-12);
        assert_eq!(c(0.0, 20.0, 0.0, 0.0).end_uncertainty_mm(12.0, both), 0.0);
        // The left view's limbs run 0.5 widths past the end: 6 mm where the right
        // view read no end, nothing where it did (its end says the tube stops), and
        // nothing at or below the run-on threshold.
        let limbs = |w: f64| ImageCheck {
            views: [view(0.0, w), view(0.0, 0.05)],
            width_px: [20.0, 20.0],
        };
        assert!((limbs(0.5).end_uncertainty_mm(12.0, [true, false]) - 6.0).abs() < 1e-12);
        assert_eq!(limbs(0.5).end_uncertainty_mm(12.0, [true, true]), 0.0);
        assert_eq!(limbs(0.5).end_uncertainty_mm(12.0, [false, true]), 0.0);
        assert_eq!(
            limbs(LIMBS_RUN_ON_WIDTHS).end_uncertainty_mm(12.0, [true, false]),
            0.0
        );
    }

    #[test]
    fn one_view_whose_tube_goes_on_past_the_end_makes_the_fit_inconsistent() {
        // Seed 10056's look 6, frame 16 (26 mm short): the right view's limbs run
        // 0.50 widths past the fitted end with 2 stations of both edges there, the
        // left view's 0.08 (its end read where the tube fades).
        let check = |limbs: f64, pairs: usize| {
            let mut right = view(0.0, limbs);
            right.beyond_pairs = pairs;
            ImageCheck {
                views: [view(0.0, 0.08), right],
                width_px: [20.0, 20.0],
            }
        };
        assert!(!check(0.50, 2).consistent());
        assert!(!check(LIMBS_RUN_ON_ALONE_WIDTHS, BEYOND_PAIRS_ALONE).consistent());
        // Limbs alone, or a pair past the end alone, are not enough in one view.
        assert!(check(0.50, 0).consistent());
        assert!(check(0.45, 2).consistent());
        assert!(check(0.0, 0).consistent());
    }

    #[test]
    fn a_view_with_less_than_half_its_edges_at_their_places_contradicts_the_fit() {
        // One limb lost all along (a limb against a ground as bright as itself) leaves
        // half the edges: that is no contradiction; fewer is.
        let with_support = |support: f64| ViewCheck {
            support,
            ..view(0.0, 0.0)
        };
        assert!(!with_support(1.0).contradicts(20.0));
        assert!(!with_support(0.5).contradicts(20.0));
        assert!(with_support(0.48).contradicts(20.0));
        // Too few stations in the image to judge by.
        let few = ViewCheck {
            stations: BODY_STATIONS / 2 - 1,
            ..with_support(0.2)
        };
        assert!(!few.contradicts(20.0));
    }
}

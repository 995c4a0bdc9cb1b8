//! The ends of the tube, looked for again along the fitted axis: every candidate is
//! read as the far rim of the end face or, where a view sees the face from its
//! front, as its near rim; the readings vote for a length; each view keeps the
//! reading that agrees, or loses its tip. The module reads the images it needs.

use super::check::{ImageCheck, LIMBS_SHORT_WIDTHS};
use super::covariance::FAINT_END_SIGMAS;
use super::measure::{edge_sqrt_weight, view_edges, ViewMeasure};
use super::refine::Refinement;
use super::{Pipeline, PLAUSIBLE_LENGTH};
use crate::model::{arc_point, Configuration};
use crate::vision::centreline::{
    end_bulge_px, end_candidates, end_gradient, end_step_sigmas, face_levels, face_steps,
    Centreline, GreyView,
};
use crate::vision::rig::{PoseExt, View};
use nalgebra::Vector2;

/// A tip residual above this (px) and this many times the other view's is an outlier.
const TIP_OUTLIER_PX: f64 = 1.5;
const TIP_OUTLIER_RATIO: f64 = 3.0;
/// The second end search starts this many tube radii before the fitted tip (clear of
/// the end face) and reaches this many widths beyond it.
const END_SEARCH_FROM_RADII: f64 = 2.5;
const END_SEARCH_REACH_WIDTHS: f64 = 1.5;
/// Looks at the ends along the fitted axis (again while the length moves by more than
/// this, mm).
const END_LOOKS: usize = 3;
const END_LOOK_AGAIN_MM: f64 = 1.0;
/// Two views' tips agree when their implied lengths are this close (mm).
const TIP_AGREE_MM: f64 = 2.0;
/// A near-rim reading's vote (a far rim's is 1): the far rim is the usual end.
const NEAR_RIM_VOTE: f64 = 0.9;
/// A reading's vote falls off as a Gaussian around it, of this width (mm) plus a
/// fraction of the length change it implies (read off a model that far from it,
/// the linearised change is that much less certain).
const TIP_VOTE_MM: f64 = 0.4;
const TIP_VOTE_PER_MM: f64 = 0.2;
/// Below this support from either view (a full vote is 1) the views disagree.
const DISAGREE_SUPPORT: f64 = 0.3;
/// The end's bulge on lines 0.35 widths off the axis (0.7 of the half-width) is
/// (1 − √(1 − 0.7²)) / 2 ≈ 0.143 of the rims' gap; below this (px) it is not read.
const SHAPE_BULGE_FRACTION: f64 = 0.143;
const MIN_BULGE_PX: f64 = 1.0;
/// A face too short for its shape to tell its rims shows itself by its level: this
/// much (grey levels) and this share of the body's contrast off the background past
/// it (the blur of a 1.2 px σ step leaks 2 % of its contrast 2.5 px out).
const FACE_MIN_GREY: f64 = 4.0;
const FACE_MIN_SHARE: f64 = 0.06;
/// Another length counts as an alternative to the chosen one from this far (mm):
/// a face seen from its front too shallow for its rims to be told apart (below
/// 3.5 px) has its near rim's readings vote for a length as far off as it is deep.
const ALTERNATIVE_FROM_MM: f64 = 0.5;
/// A fitted end counts as clean in both images below this misfit (tube widths,
/// [`end_misfit_widths`]): none at the checks' resolution (their stations lie
/// 2–3 px apart, so any run without edges or of limbs past the end reads ≥ 0.1).
/// On tuning seeds 601/607 and light sweep 13 every shorter end that was right
/// read 0; the two that were wrong 0.14 and 0.70.
const CLEAN_END_WIDTHS: f64 = 0.05;
/// A near-rim and a far-rim reading this close (mm) are one face's two rims.
const BOTH_RIMS_MM: f64 = 1.0;

/// One reading of an end candidate: where, as which rim, the length change it
/// implies (mm) and the candidate's rank in its view's search.
#[derive(Debug, Clone, Copy)]
struct TipReading {
    px: Vector2<f64>,
    near: bool,
    dl_mm: f64,
    rank: usize,
    /// Found past the trace's one-edge stations: counts only where the other view
    /// agrees (clutter continuing a tube also ends somewhere).
    beyond: bool,
}

impl TipReading {
    /// Its vote: far rims fully, near rims a little less, later candidates a little
    /// less again.
    fn weight(&self) -> f64 {
        (if self.near { NEAR_RIM_VOTE } else { 1.0 }) - 0.05 * self.rank as f64
    }

    /// Its vote for the length change `l`.
    fn vote(&self, l: f64) -> f64 {
        let width = TIP_VOTE_MM + TIP_VOTE_PER_MM * self.dl_mm.abs();
        self.weight() * (-0.5 * ((self.dl_mm - l) / width).powi(2)).exp()
    }
}

/// How a look at the ends ranks: no tube past its end first, then no end past the
/// tube, then more tips, then the smaller variance of the length.
struct LookRank {
    tube_beyond: bool,
    /// Both views' limbs stop short of the end of a look that took both views' ends:
    /// an end face read by its near rim where the images show its far rim carries
    /// the fit past the tube. A view without an end of its own is no witness (the
    /// tube may fade before its end there, which is why it found none).
    stops_short: bool,
    tips: usize,
    length_var: f64,
}

impl LookRank {
    fn cmp(&self, other: &LookRank) -> std::cmp::Ordering {
        self.tube_beyond
            .cmp(&other.tube_beyond)
            .then(self.stops_short.cmp(&other.stops_short))
            .then(other.tips.cmp(&self.tips))
            .then(self.length_var.total_cmp(&other.length_var))
    }
}

/// What the looks at the ends settled on.
pub(super) struct Settled {
    pub refinement: Option<Refinement>,
    pub measures: Vec<ViewMeasure>,
    /// Where the views' own ends disagreed and one stood alone: by how much (mm).
    pub end_disagreement_mm: Option<f64>,
    /// Where both views' ends agreed: the best-supported other length.
    pub end_alternative: Option<EndAlternative>,
}

impl Pipeline {
    /// Looks at the ends along the fitted axis, refitting after each look that moved
    /// a tip (the measured centre near the tip can sit off the axis, and off-axis
    /// lines meet a face-on end face early), then drops a tip that disagrees with the
    /// fit by far more than the other view's.
    pub(super) fn settle_ends(
        &self,
        views: &[GreyView; 2],
        lines: &[Centreline],
        mut refined: Option<Refinement>,
        mut measures: Vec<ViewMeasure>,
    ) -> Settled {
        let mut looks: Vec<(Option<Refinement>, Vec<ViewMeasure>, Option<EndChoice>)> = Vec::new();
        let mut choice = None;
        for _ in 0..END_LOOKS {
            let Some(fit) = &refined else { break };
            let q = fit.configuration;
            let Some(c) = self.choose_ends(views, lines, &q, &mut measures) else {
                break;
            };
            choice = Some(c);
            let next = self.refine(q, &measures).or(refined);
            let moved = next.as_ref().is_some_and(|n| {
                (n.configuration.length_mm - q.length_mm).abs() > END_LOOK_AGAIN_MM
            });
            refined = next;
            looks.push((refined, measures.clone(), choice));
            if !moved {
                break;
            }
        }
        // The looks can alternate between both views' ends and one view's alone (the
        // length then ill-determined along that view's rays): keep a look with both
        // views' ends if there is one (two rays fix the tip; a one-view fit through a
        // wrong end can still report a small variance), then the best-determined —
        // but first a look whose end the images do not show the tube going on past
        // (a shaded stretch before the end can read as the end in both views), nor
        // stopping short of (the looks can alternate between two readings of an end
        // face whose rims its shape does not tell apart).
        if looks.len() > 1 {
            let ranks: Vec<LookRank> = looks
                .iter()
                .map(|(r, m, _)| {
                    let q = r.as_ref().map(|x| &x.configuration);
                    let tips = m.iter().filter(|v| v.tip.is_some()).count();
                    LookRank {
                        tube_beyond: q.is_some_and(|q| {
                            self.tube_beyond_end(views, q) || self.limbs_run_on(views, q)
                        }),
                        stops_short: tips == m.len()
                            && q.is_some_and(|q| self.limbs_stop_short(views, q)),
                        tips,
                        length_var: r.as_ref().map_or(f64::MAX, |x| x.scatter[(2, 2)]),
                    }
                })
                .collect();
            if let Some((_, best)) = ranks.iter().zip(looks).min_by(|(a, _), (b, _)| a.cmp(b)) {
                refined = best.0;
                measures = best.1;
                choice = best.2;
            }
        }
        let (refinement, dropped_mm) = self.drop_outlier_tip(refined, &mut measures);
        Settled {
            refinement,
            measures,
            end_disagreement_mm: choice.and_then(|c| c.disagreement_mm).or(dropped_mm),
            end_alternative: choice.and_then(|c| c.alternative),
        }
    }

    /// A tip that touches clutter (a bright bar continuing the tube) is found too far
    /// out in that view: with both tips seen, drop one that disagrees with the fit by
    /// far more than the other, and fit again. Returns the fit and, where a tip was
    /// dropped, how far (mm of length) it lies from the new fit's end: the length
    /// then rests on the other view's end, as certain as the choice between them.
    fn drop_outlier_tip(
        &self,
        refined: Option<Refinement>,
        measures: &mut [ViewMeasure],
    ) -> (Option<Refinement>, Option<f64>) {
        let Some(q) = refined.as_ref().map(|r| r.configuration) else {
            return (refined, None);
        };
        let r: Vec<Option<f64>> = View::BOTH
            .into_iter()
            .map(|view| {
                let m = &measures[view.index()];
                m.tip
                    .and_then(|t| self.tip_residual_px(&q, view, &t, m.tip_near))
            })
            .collect();
        if let (Some(a), Some(b)) = (r[0], r[1]) {
            let (worst, other) = if a.abs() > b.abs() { (0, b) } else { (1, a) };
            let bad = a.abs().max(b.abs());
            if bad > TIP_OUTLIER_PX && bad > TIP_OUTLIER_RATIO * other.abs() {
                let view = View::BOTH[worst];
                let (tip, near) = (measures[worst].tip, measures[worst].tip_near);
                measures[worst].drop_tip();
                let again = self.refine(q, measures).or(refined);
                let gap_mm = again.as_ref().zip(tip).and_then(|(r, t)| {
                    self.implied_length_change(&r.configuration, view, &t, near)
                        .map(f64::abs)
                });
                return (again, gap_mm);
            }
        }
        (refined, None)
    }

    /// Picks each view's end among the candidates found along the fitted axis. The
    /// readings vote for the length change they imply; each view then takes its
    /// reading within [`TIP_AGREE_MM`] of the winner, or loses its tip. When no length
    /// has both views behind it, the longer view's end stands. Returns whether any
    /// tip changed (`None`: none did), and by how much the views' own ends disagree.
    fn choose_ends(
        &self,
        views: &[GreyView; 2],
        lines: &[Centreline],
        q: &Configuration,
        measures: &mut [ViewMeasure],
    ) -> Option<EndChoice> {
        let readings: [Vec<TipReading>; 2] = View::BOTH.map(|view| {
            let k = view.index();
            let mut h = self.tip_readings(&views[k], &lines[k], q, view);
            keep_one_face_reading(&mut h);
            h
        });
        let readings = self.without_ends_limbs_run_past(views, q, readings);
        if readings[0].is_empty() && readings[1].is_empty() {
            return None;
        }
        let before: Vec<(Option<Vector2<f64>>, bool)> =
            measures.iter().map(|m| (m.tip, m.tip_near)).collect();
        let mut choice = chosen_length_change(&readings);
        if let Some(own) = choice.own_dl_mm {
            choice.dl_mm = self.judged_end(views, lines, q, &readings, measures, own);
        }
        let target = choice.dl_mm;
        self.take_ends(views, lines, q, &readings, target, measures);
        // A view whose end was dropped without another of its readings taken (it
        // had none near the chosen length): the length rests on the other view's
        // end, as certain as the choice between the two.
        if choice.disagreement_mm.is_none() {
            choice.disagreement_mm = View::BOTH
                .into_iter()
                .filter(|v| measures[v.index()].tip.is_none())
                .filter_map(|view| {
                    let (tip, near) = before[view.index()];
                    self.implied_length_change(q, view, &tip?, near)
                        .map(|dl| (dl - target).abs())
                })
                .reduce(f64::max);
        }
        let changed = measures
            .iter()
            .zip(&before)
            .any(|(m, b)| m.tip != b.0 || m.tip_near != b.1);
        changed.then_some(choice)
    }

    /// [`Self::take_end`] in both views for the length change `target`.
    fn take_ends(
        &self,
        views: &[GreyView; 2],
        lines: &[Centreline],
        q: &Configuration,
        readings: &[Vec<TipReading>; 2],
        target: f64,
        measures: &mut [ViewMeasure],
    ) {
        for view in View::BOTH {
            let k = view.index();
            self.take_end(
                view,
                &views[k],
                &lines[k],
                q,
                &readings[k],
                target,
                &mut measures[k],
            );
        }
    }

    /// Where the views' own ends disagree, which is the tube's: each fitted in
    /// turn and judged by both images ([`end_misfit_widths`]). The shorter wins
    /// only where both images show its end clean and the longer's not: clutter
    /// continuing the tube in one view carries that view's end on, and the other
    /// view then shows no edges up to the fit's end. Otherwise the longer stands:
    /// a shaded stretch read as the end leaves the limbs running on past it, and a
    /// dim end a run without edges before it.
    fn judged_end(
        &self,
        views: &[GreyView; 2],
        lines: &[Centreline],
        q: &Configuration,
        readings: &[Vec<TipReading>; 2],
        measures: &[ViewMeasure],
        own_dl_mm: [f64; 2],
    ) -> f64 {
        let (long, short) = (
            own_dl_mm[0].max(own_dl_mm[1]),
            own_dl_mm[0].min(own_dl_mm[1]),
        );
        let misfit = |target: f64| {
            let mut m = measures.to_vec();
            self.take_ends(views, lines, q, readings, target, &mut m);
            self.refine(*q, &m)
                .filter(|r| self.plausible(&r.configuration))
                .and_then(|r| self.check_against_images(*views, &r.configuration, [false; 2]))
                .map_or(f64::INFINITY, |c| end_misfit_widths(&c))
        };
        let short_misfit = misfit(short);
        if short_misfit <= CLEAN_END_WIDTHS && short_misfit < misfit(long) {
            short
        } else {
            long
        }
    }

    /// The readings without those that both views' limbs run on past (a shaded
    /// stretch or a dim middle read as the end: the silhouette goes on), unless that
    /// leaves none.
    fn without_ends_limbs_run_past(
        &self,
        views: &[GreyView; 2],
        q: &Configuration,
        readings: [Vec<TipReading>; 2],
    ) -> [Vec<TipReading>; 2] {
        let run_past = |dl: f64| {
            let at = Configuration {
                length_mm: q.length_mm + dl,
                ..*q
            };
            self.limbs_run_on(views, &at)
        };
        let kept = readings.clone().map(|h| {
            h.into_iter()
                .filter(|r| !run_past(r.dl_mm))
                .collect::<Vec<_>>()
        });
        if kept.iter().all(|h| h.is_empty()) {
            readings
        } else {
            kept
        }
    }

    /// Every reading of every end candidate in one view: the candidates along the
    /// fitted axis, and the end the trace found past its one-edge stations (beyond
    /// the reach of a search along this fit's axis, which stopped where the edge
    /// pairs did); each read as a far rim, and as a near rim where the face is seen
    /// from its front. A reading that implies a length the body cannot have is no
    /// end (clutter continuing the tube beyond it, typically).
    fn tip_readings(
        &self,
        img: &GreyView,
        line: &Centreline,
        q: &Configuration,
        view: View,
    ) -> Vec<TipReading> {
        let l0 = self.model.robot().length_mm;
        let possible = |dl: &f64| {
            let l = q.length_mm + dl;
            l >= PLAUSIBLE_LENGTH.0 * l0 && l <= PLAUSIBLE_LENGTH.1 * l0
        };
        let cands = self.end_along_model(img, view, q, line.width_px, line.background_grey);
        // A cap hides the face: which rim is seen follows from the geometry alone.
        let gap_px = self
            .face_rim_gap_px(q, view)
            .filter(|_| self.model.robot().tip_cap_mm.is_none());
        let face_seen = gap_px.is_some_and(|d| d > 1.0);
        let along = self.tip_geometry_in_rig(q, view).map(|t| t.along);
        let searched = cands.len();
        let w = line.width_px;
        let beyond = line
            .tip_beyond
            .filter(|t| cands.iter().all(|c| (c - t).norm() > 0.5 * w));
        let cands: Vec<Vector2<f64>> = cands.into_iter().chain(beyond).collect();
        // A reading of candidate `rank` as the rim `near` at `px`, where the length
        // it implies is one the body can have.
        let read = |px: Vector2<f64>, near: bool, rank: usize| {
            self.implied_length_change(q, view, &px, near)
                .filter(possible)
                .map(|dl_mm| TipReading {
                    px,
                    near,
                    dl_mm,
                    rank,
                    beyond: rank >= searched,
                })
        };
        let mut out = Vec::new();
        for (rank, c) in cands.iter().enumerate() {
            // A face whose shape does not tell its rims apart ([`seen_rims`]: too
            // shallow, or neither convex nor concave enough) but of its own level
            // between the body's and the background's: the model of the end places
            // its near rim, whichever rim the candidate was.
            let rims = gap_px
                .zip(along)
                .filter(|_| face_seen)
                .and_then(|(g, a)| seen_rims(img, c, a, w, g));
            let shallow = gap_px.is_some_and(too_shallow_to_show_its_shape);
            let near_rim = gap_px
                .zip(along)
                .filter(|_| face_seen && (shallow || rims.is_none()))
                .and_then(|(g, a)| {
                    let f = face_steps(img, *c, a, w, g).filter(|f| f.shows_face())?;
                    Some(c + a * f.near_rim_px)
                });
            if let Some(px) = near_rim {
                out.extend(read(px, true, rank));
                continue;
            }
            for near in [false, true] {
                if (near && !face_seen) || rims.is_some_and(|r| if near { !r.near } else { !r.far })
                {
                    continue;
                }
                out.extend(read(*c, near, rank));
            }
        }
        out
    }

    /// Sets one view's tip to its reading nearest the chosen length change `target`
    /// (its edges then end at that end), or, without one, keeps a traced tip only if
    /// it agrees; a view left without an end has its edges end where the chosen end
    /// projects (a trace can run on along clutter continuing the tube until it leaves
    /// the image).
    #[allow(clippy::too_many_arguments)]
    fn take_end(
        &self,
        view: View,
        img: &GreyView,
        line: &Centreline,
        q: &Configuration,
        readings: &[TipReading],
        target: f64,
        m: &mut ViewMeasure,
    ) {
        let pick = readings
            .iter()
            .filter(|h| (h.dl_mm - target).abs() <= TIP_AGREE_MM)
            .min_by(|x, y| {
                let cx = (x.dl_mm - target).abs() + (1.0 - x.weight());
                let cy = (y.dl_mm - target).abs() + (1.0 - y.weight());
                cx.total_cmp(&cy)
            });
        if let Some(h) = pick {
            m.tip = Some(h.px);
            m.tip_near = h.near;
            // Edges up to a far rim chosen before the traced end (the trace ran on
            // along clutter); a near rim lies before the face's centre, up to which
            // the body's silhouette runs: edges as traced.
            if !h.near {
                m.edges = view_edges(line, m.g90, Some(h.px), true);
            }
            m.tip_sw = self.tip_strength(img, q, view, h.px, m.g90);
            return;
        }
        let agrees = readings.is_empty()
            && m.tip.is_some_and(|t| {
                self.implied_length_change(q, view, &t, false)
                    .is_some_and(|dl| (dl - target).abs() <= TIP_AGREE_MM)
            });
        if agrees {
            return;
        }
        m.drop_tip();
        let chosen = Configuration {
            length_mm: q.length_mm + target,
            ..*q
        };
        if let Some(end) = self.tip_geometry_in_rig(&chosen, view) {
            m.edges = view_edges(line, m.g90, Some(end.centre_px), false);
        }
    }

    /// √ weight of an end found at `px` in `view`: its gradient along the projected
    /// axis of `q`, over the view's edge gradient `g90`, squared and clamped as an
    /// edge's.
    fn tip_strength(
        &self,
        img: &GreyView,
        q: &Configuration,
        view: View,
        px: Vector2<f64>,
        g90: f64,
    ) -> f64 {
        let dir = self.tip_geometry_in_rig(q, view).map(|t| t.along);
        match dir.and_then(|d| end_gradient(img, px, d)) {
            Some(grad) => edge_sqrt_weight(grad, g90.max(1e-9)),
            None => 1.0,
        }
    }

    /// Marks each view's tip faint or not along the axis of `q` (see
    /// [`FAINT_END_SIGMAS`]); whether any is.
    pub(super) fn mark_faint_ends(
        &self,
        views: &[GreyView; 2],
        q: &Configuration,
        measures: &mut [ViewMeasure],
    ) -> bool {
        let mut any = false;
        for view in View::BOTH {
            let Some(m) = measures.get_mut(view.index()) else {
                continue;
            };
            m.tip_faint = m.tip.is_some_and(|t| {
                self.tip_geometry_in_rig(q, view)
                    .and_then(|g| end_step_sigmas(&views[view.index()], t, g.along))
                    .is_some_and(|s| s < FAINT_END_SIGMAS)
            });
            any |= m.tip_faint;
        }
        any
    }

    /// Along-axis distance (px) between the far and near rims of the end face in
    /// `view`, when that camera sees the face from its front; `None` when it does not.
    fn face_rim_gap_px(&self, q: &Configuration, view: View) -> Option<f64> {
        let t = self.tip_geometry_in_rig(q, view)?;
        t.towards_camera.then_some(t.beyond_px + t.before_px)
    }

    /// The end of the tube searched along the projected axis of a fitted arc.
    fn end_along_model(
        &self,
        img: &GreyView,
        view: View,
        q: &Configuration,
        width_px: f64,
        bg: f64,
    ) -> Vec<Vector2<f64>> {
        let Ok(pose) = self.rig.cam_from_base(view) else {
            return Vec::new();
        };
        let cam = self.rig.camera(view);
        let r = self.model.robot().outer_radius_mm;
        let s_from = (q.length_mm - END_SEARCH_FROM_RADII * r).max(0.5 * q.length_mm);
        let (Some(from), Some(end)) = (
            cam.project(&pose.apply(&arc_point(q, s_from))),
            cam.project(&pose.apply(&arc_point(q, q.length_mm))),
        ) else {
            return Vec::new();
        };
        let Some(along) = (end - from).try_normalize(1e-9) else {
            return Vec::new();
        };
        let reach = (end - from).norm() + END_SEARCH_REACH_WIDTHS * width_px;
        end_candidates(img, from, along, width_px, bg, 0.3 * width_px, reach)
    }

    /// The change of length (mm) that would put the predicted end of `view` on
    /// `measured`, to first order.
    fn implied_length_change(
        &self,
        q: &Configuration,
        view: View,
        measured: &Vector2<f64>,
        near: bool,
    ) -> Option<f64> {
        const DL: f64 = 0.5;
        let r0 = self.tip_residual_px(q, view, measured, near)?;
        let longer = Configuration {
            length_mm: q.length_mm + DL,
            ..*q
        };
        let r1 = self.tip_residual_px(&longer, view, measured, near)?;
        let j = (r1 - r0) / DL;
        (j.abs() > 0.05).then(|| -r0 / j)
    }
}

/// Which rims of a face seen from its front an end candidate can be.
#[derive(Debug, Clone, Copy)]
struct Rims {
    near: bool,
    far: bool,
}

/// A face whose rims lie `gap_px` apart bulges the end by less than
/// [`MIN_BULGE_PX`] ([`SHAPE_BULGE_FRACTION`] of the gap): too little for its shape
/// to tell which rim the end is.
fn too_shallow_to_show_its_shape(gap_px: f64) -> bool {
    SHAPE_BULGE_FRACTION * gap_px < MIN_BULGE_PX
}

/// The rims an end at `c` can be, from its shape ([`end_bulge_px`]): where the face's
/// rims lie `gap_px` apart along the axis, the rim ellipse's vertex leads the lines
/// 0.35 widths off the axis by [`SHAPE_BULGE_FRACTION`] of the gap —
/// behind them for a far rim (convex), ahead of them for a near rim (a dim face
/// cutting into the body: concave). A bulge of at least half that either way
/// decides; `None` (either rim) when the gap is too short to tell or the shape
/// cannot be read.
fn seen_rims(
    img: &GreyView,
    c: &Vector2<f64>,
    along: Vector2<f64>,
    width_px: f64,
    gap_px: f64,
) -> Option<Rims> {
    let expected = SHAPE_BULGE_FRACTION * gap_px;
    if too_shallow_to_show_its_shape(gap_px) {
        return face_seen_past(img, c, along, width_px, gap_px).then_some(Rims {
            near: true,
            far: false,
        });
    }
    let bulge = end_bulge_px(img, *c, along, width_px, 0.6 * gap_px + 2.0)?;
    if bulge > 0.5 * expected {
        Some(Rims {
            near: true,
            far: false,
        })
    } else if bulge < -0.5 * expected {
        Some(Rims {
            near: false,
            far: true,
        })
    } else {
        None
    }
}

/// Too short a face for its shape to tell ([`seen_rims`]): the candidate at `c` is
/// the face's near rim when the region between it and where the far rim would be
/// differs from the background past that rim (a face of its own level), by
/// [`FACE_MIN_GREY`] and [`FACE_MIN_SHARE`] of the body's contrast. Past a far rim
/// the background begins at the candidate: both regions read the same.
fn face_seen_past(
    img: &GreyView,
    c: &Vector2<f64>,
    along: Vector2<f64>,
    width_px: f64,
    gap_px: f64,
) -> bool {
    face_levels(img, *c, along, width_px, gap_px).is_some_and(|l| {
        (l.face - l.beyond).abs() > FACE_MIN_GREY.max(FACE_MIN_SHARE * (l.body - l.beyond).abs())
    })
}

/// A view that shows both rims of a face seen from the front: a candidate whose
/// near-rim reading agrees with another's far-rim reading is that near rim (never
/// the far one), and the other is that far rim.
fn keep_one_face_reading(h: &mut Vec<TipReading>) {
    let mut near_only: Vec<usize> = Vec::new();
    let mut far_only: Vec<usize> = Vec::new();
    for a in h.iter().filter(|a| a.near) {
        for b in h.iter().filter(|b| !b.near && b.rank != a.rank) {
            if (a.dl_mm - b.dl_mm).abs() <= BOTH_RIMS_MM {
                near_only.push(a.rank);
                far_only.push(b.rank);
            }
        }
    }
    h.retain(|c| {
        !((near_only.contains(&c.rank) && !c.near) || (far_only.contains(&c.rank) && c.near))
    });
}

/// One view's support for length change `l`: its best reading's vote, plus half the
/// best vote of another candidate (both rims seen).
fn support(readings: &[TipReading], l: f64) -> f64 {
    let Some(first) = readings
        .iter()
        .max_by(|a, b| a.vote(l).total_cmp(&b.vote(l)))
    else {
        return 0.0;
    };
    let second = readings
        .iter()
        .filter(|h| h.rank != first.rank)
        .map(|h| h.vote(l))
        .fold(0.0, f64::max);
    first.vote(l) + 0.5 * second
}

/// The length change both views' readings support best. Every reading votes for the
/// lengths near its own: where the face is seen its two rims both vote for the true
/// length, while the near rim misread as the far one gets only the misreadings of
/// the other view. When both views found ends but no length has both behind it, an
/// end is far more often lost early (a dim or clutter-masked tip) than found beyond
/// the tube (a bar of clutter continuing it is cut off by the narrow-span test), so
/// the longer view's own first reading stands.
fn chosen_length_change(readings: &[Vec<TipReading>; 2]) -> EndChoice {
    // Lengths voted on: every reading, and the midpoint of every pair across views.
    let mut trials: Vec<f64> = readings.iter().flatten().map(|h| h.dl_mm).collect();
    for a in &readings[0] {
        for b in &readings[1] {
            trials.push(0.5 * (a.dl_mm + b.dl_mm));
        }
    }
    let mut best = (f64::MIN, 0.0);
    for &l in &trials {
        let sc = support(&readings[0], l) + support(&readings[1], l);
        if sc > best.0 + 1e-9 {
            best = (sc, l);
        }
    }
    let target = best.1;
    let mut alternative: Option<EndAlternative> = None;
    for &l in trials
        .iter()
        .filter(|l| (*l - target).abs() > ALTERNATIVE_FROM_MM)
    {
        let share = (support(&readings[0], l) + support(&readings[1], l)) / best.0;
        if alternative.is_none_or(|x| share > x.support_share) {
            alternative = Some(EndAlternative {
                gap_mm: (l - target).abs(),
                support_share: share,
            });
        }
    }
    if !readings[0].is_empty()
        && !readings[1].is_empty()
        && support(&readings[0], target).min(support(&readings[1], target)) < DISAGREE_SUPPORT
    {
        let own = |h: &[TipReading]| {
            h.iter()
                .filter(|h| !h.beyond)
                .max_by(|a, b| a.weight().total_cmp(&b.weight()))
                .map_or(f64::MIN, |h| h.dl_mm)
        };
        let (a, b) = (own(&readings[0]), own(&readings[1]));
        let both = a > f64::MIN && b > f64::MIN;
        return EndChoice {
            dl_mm: a.max(b),
            disagreement_mm: both.then(|| (a - b).abs()),
            alternative: None,
            own_dl_mm: both.then_some([a, b]),
        };
    }
    EndChoice {
        dl_mm: target,
        disagreement_mm: None,
        alternative,
        own_dl_mm: None,
    }
}

/// How far (tube widths, both views summed) a fitted shape's end misses the
/// tube's in the images: the run without edges reaching the fitted end (the fit
/// runs on past the tube) and the limbs running on past it (the tube runs on).
fn end_misfit_widths(check: &ImageCheck) -> f64 {
    check
        .views
        .iter()
        .zip(check.width_px)
        .map(|(v, w)| {
            let short = if v.limbs_short_of_end_widths > LIMBS_SHORT_WIDTHS {
                v.limbs_short_of_end_widths
            } else {
                0.0
            };
            v.end_gap_px / w.max(1.0) + v.limbs_past_end_widths.max(0.0) + short
        })
        .sum()
}

/// The best-supported length change other than the chosen one (farther than
/// [`ALTERNATIVE_FROM_MM`] from it): how far, and its support as a share of the chosen
/// one's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct EndAlternative {
    pub gap_mm: f64,
    pub support_share: f64,
}

/// The length change the ends settle on, and, where the two views' own ends
/// disagree (one view's end then stands alone), by how much they do (mm).
#[derive(Debug, Clone, Copy, PartialEq)]
struct EndChoice {
    dl_mm: f64,
    disagreement_mm: Option<f64>,
    alternative: Option<EndAlternative>,
    /// Where the views disagree: each view's own end (length change, mm).
    own_dl_mm: Option<[f64; 2]>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(dl_mm: f64, near: bool, rank: usize) -> TipReading {
        TipReading {
            px: Vector2::zeros(),
            near,
            dl_mm,
            rank,
            beyond: false,
        }
    }

    #[test]
    fn the_views_agree_on_the_length_both_support() {
        // Left: the true end at +0.3 mm and a clutter blob at +6 mm; right: +0.4 mm.
        let r = [
            vec![reading(0.3, false, 0), reading(6.0, false, 1)],
            vec![reading(0.4, false, 0)],
        ];
        let l = chosen_length_change(&r);
        assert!((l.dl_mm - 0.35).abs() < 1e-12, "{l:?}");
        assert_eq!(l.disagreement_mm, None);
    }

    #[test]
    fn a_second_supported_length_is_reported_with_its_share() {
        // The clutter blob of the test above, one view's: a weak alternative, 5.7 mm
        // off, with that view's vote alone (≈ 1 of the chosen length's ≈ 2).
        let r = [
            vec![reading(0.3, false, 0), reading(6.0, false, 1)],
            vec![reading(0.4, false, 0)],
        ];
        let a = chosen_length_change(&r).alternative.unwrap();
        assert!((a.gap_mm - 5.65).abs() < 1e-9, "{a:?}");
        assert!(a.support_share < 0.55, "{a:?}");
        // Both views see a second end 5 mm on (the far rim of one, a near rim in the
        // other): nearly as much support, from both.
        let r = [
            vec![reading(0.0, false, 0), reading(5.0, false, 1)],
            vec![reading(0.1, false, 0), reading(5.1, true, 0)],
        ];
        let c = chosen_length_change(&r);
        assert!((c.dl_mm - 0.05).abs() < 1e-9, "{c:?}");
        let a = c.alternative.unwrap();
        assert!((a.gap_mm - 5.0).abs() < 1e-9, "{a:?}");
        // Votes 0.95 and 0.9 against 1 and 1 (each a little less off their centres).
        assert!((0.85..1.0).contains(&a.support_share), "{a:?}");
    }

    #[test]
    fn without_agreement_the_longer_views_own_end_stands() {
        // 5 mm apart: no length has both behind it; ends are lost early, not late.
        let r = [vec![reading(-5.0, false, 0)], vec![reading(0.2, false, 0)]];
        let c = chosen_length_change(&r);
        assert_eq!(c.dl_mm, 0.2);
        assert!((c.disagreement_mm.unwrap() - 5.2).abs() < 1e-12);
    }

    #[test]
    fn a_face_seen_from_the_front_is_read_as_its_two_rims() {
        // Candidate 0 read as near rim agrees with candidate 1 read as far rim: 0 is
        // only the near rim, 1 only the far rim.
        let mut h = vec![
            reading(-2.0, false, 0),
            reading(0.1, true, 0),
            reading(0.5, false, 1),
            reading(2.0, true, 1),
        ];
        keep_one_face_reading(&mut h);
        let kept: Vec<(usize, bool)> = h.iter().map(|r| (r.rank, r.near)).collect();
        assert_eq!(kept, vec![(0, true), (1, false)]);
    }

    #[test]
    fn votes_fall_off_with_distance_and_widen_with_the_implied_change() {
        let near = reading(0.0, false, 0);
        let far = reading(4.0, false, 0);
        assert_eq!(near.vote(0.0), 1.0);
        // One vote width away (0.4 mm at dl = 0): e^−½.
        assert!((near.vote(0.4) - (-0.5f64).exp()).abs() < 1e-12);
        // At dl = 4 mm the width is 0.4 + 0.8 = 1.2 mm.
        assert!((far.vote(5.2) - (-0.5f64).exp()).abs() < 1e-12);
        assert!((reading(0.0, true, 2).weight() - (NEAR_RIM_VOTE - 0.1)).abs() < 1e-12);
    }
}

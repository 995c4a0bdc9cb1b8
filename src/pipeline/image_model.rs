//! The image model: where a configuration puts the tube's silhouette and its end in
//! each view, and the residuals of the measured edges and tips against them.

use super::measure::ViewMeasure;
use super::refine::Width;
use super::Pipeline;
use crate::model::{arc_frame, arc_frames_array, arc_point, ArcFrame, Configuration};
use crate::vision::rig::{Pose, PoseExt, View};
use nalgebra::{Vector2, Vector3};

/// Model samples along the arc for the image residuals.
pub const MODEL_SAMPLES: usize = 40;
/// Weight of a tip as sharp as the view's sharp edges, relative to one edge: the tip
/// is the only measurement of length along the axis. A dimmer end counts for less,
/// (its gradient / the edges')², see [`ViewMeasure`]'s `tip_sw`.
pub const TIP_WEIGHT: f64 = 8.0;
/// Rim points sampled to find the end of the tube's outline: the reach along the
/// axis is a smooth periodic function of the angle round the rim, whose harmonics
/// fall off as (r / depth)ᵏ; 8 samples give its first three exactly.
const RIM_SAMPLES: usize = 8;
/// Points round the end face's rim for its projected outline (the rim edges'
/// residuals): at 32 the polygon lies within 0.005 radii of the ellipse.
pub const RIM_OUTLINE_SAMPLES: usize = 32;

/// (sin, cos) of the [`RIM_OUTLINE_SAMPLES`] angles round the rim, computed once.
fn rim_outline_unit() -> &'static [(f64, f64); RIM_OUTLINE_SAMPLES] {
    static UNIT: std::sync::OnceLock<[(f64, f64); RIM_OUTLINE_SAMPLES]> =
        std::sync::OnceLock::new();
    UNIT.get_or_init(|| {
        std::array::from_fn(|k| {
            (std::f64::consts::TAU * k as f64 / RIM_OUTLINE_SAMPLES as f64).sin_cos()
        })
    })
}
/// (sin, cos) of the rim samples' angles, k · 45°: the rim points and their
/// harmonics both read them.
const RIM_UNIT: [(f64, f64); RIM_SAMPLES] = {
    use std::f64::consts::FRAC_1_SQRT_2 as H;
    [
        (0.0, 1.0),
        (H, H),
        (1.0, 0.0),
        (H, -H),
        (0.0, -1.0),
        (-H, -H),
        (-1.0, 0.0),
        (-H, H),
    ]
};

/// The fit's parameters (θ cos ϕ, θ sin ϕ, Lc): the curvature vector form, smooth
/// at straight.
pub fn to_params(q: &Configuration) -> Vector3<f64> {
    Vector3::new(
        q.theta_rad * q.phi_rad.cos(),
        q.theta_rad * q.phi_rad.sin(),
        q.length_mm,
    )
}

/// The configuration of parameters `x` (ϕ = 0 when straight).
pub fn from_params(x: &Vector3<f64>) -> Configuration {
    let theta = x[0].hypot(x[1]);
    let phi = if theta > 0.0 {
        x[1].atan2(x[0]).rem_euclid(std::f64::consts::TAU)
    } else {
        0.0
    };
    Configuration {
        theta_rad: theta,
        phi_rad: phi,
        length_mm: x[2],
    }
}

/// Where the end of the tube appears in one view.
#[derive(Debug, Clone, Copy)]
pub struct TipGeometry {
    /// Projected centre of the end face (px).
    pub centre_px: Vector2<f64>,
    /// Projected axis direction there (unit).
    pub along: Vector2<f64>,
    /// How far (px) the end face's rim reaches beyond the centre along `along`, and
    /// before it (the two differ under perspective: the nearer half is imaged larger).
    pub beyond_px: f64,
    pub before_px: f64,
    /// The tip points towards this camera: its end face, or its cap, faces it.
    pub towards_camera: bool,
}

impl TipGeometry {
    /// Where the tube's outline ends along the axis. A free end: the far rim, or,
    /// for `near`, the near rim of a face seen from its front. A tube ending in a
    /// cap (`capped`): the half of its boundary circle that faces the camera,
    /// whatever `near` — the near rim when the tip points towards the camera (the
    /// cap, nearer, hides the rest), the far rim otherwise.
    pub fn outline_end(&self, near: bool, capped: bool) -> Vector2<f64> {
        let near = if capped { self.towards_camera } else { near };
        if near {
            self.centre_px - self.along * self.before_px
        } else {
            self.centre_px + self.along * self.beyond_px
        }
    }

    /// How far (px) the outline's end lies from the face's centre: the depth of the
    /// face as seen, 0 side-on, the tube's radius end-on.
    pub fn face_depth_px(&self, near: bool, capped: bool) -> f64 {
        let near = if capped { self.towards_camera } else { near };
        if near {
            self.before_px
        } else {
            self.beyond_px
        }
    }
}

/// The tip's frame and where its centre and axis appear in one view: what the tip's
/// residual and the rim are computed from, projected once.
struct TipAxis {
    frame: ArcFrame,
    centre_px: Vector2<f64>,
    along: Vector2<f64>,
}

/// Both silhouette lines of an arc in one view, at every model sample: `lines[0]`
/// on the negative side of the projected axis (`along × (edge − centre)` < 0),
/// `lines[1]` on the positive, as the edges' `side` says.
struct Silhouettes {
    lines: [[Vector2<f64>; MODEL_SAMPLES + 1]; 2],
    /// The line through `axis + u·r` is the positive one.
    swapped: bool,
}

impl Silhouettes {
    fn polylines(&self) -> [Polyline<[Segment; MODEL_SAMPLES]>; 2] {
        [
            Polyline::on_stack(&self.lines[0]),
            Polyline::on_stack(&self.lines[1]),
        ]
    }

    /// These lines in `other`'s order: a nearby shape's, for the rate each vertex
    /// moves at, whichever way its middle sample happened to decide.
    fn ordered_as(mut self, other: &Silhouettes) -> Silhouettes {
        if self.swapped != other.swapped {
            self.lines.swap(0, 1);
            self.swapped = other.swapped;
        }
        self
    }
}

/// The projected end face as the tip's residual reads it: no allocation, at every
/// evaluation of the fit.
struct RimRing {
    /// Projected centre of the face.
    centre_px: Vector2<f64>,
    /// The projected rim at [`RIM_OUTLINE_SAMPLES`] points, closed (the first
    /// repeated at the end).
    points: [Vector2<f64>; RIM_OUTLINE_SAMPLES + 1],
}

/// The end face's rim as one view sees it.
pub struct RimOutline {
    /// Projected centre of the face, as [`TipGeometry`]'s.
    pub centre_px: Vector2<f64>,
    /// The projected rim, closed (the first point repeated at the end).
    pub points: Vec<Vector2<f64>>,
    /// What [`Polyline::signed_distance`] to `points` is multiplied by to be
    /// positive outside the rim, whichever way round the projection runs.
    pub outward_sign: f64,
}

impl RimOutline {
    /// Signed distance (px) of `p` from the rim's outline, positive outside.
    pub fn distance_px(&self, poly: &Polyline, p: &Vector2<f64>) -> f64 {
        self.outward_sign * poly.signed_distance(p, &mut 0)
    }
}

impl ViewMeasure {
    /// What the tip's residual is multiplied by: its weight's square root. Dividing
    /// by it gives the tip's miss in pixels.
    pub(crate) fn tip_residual_scale(&self) -> f64 {
        TIP_WEIGHT.sqrt() * self.tip_sw
    }
}

impl Pipeline {
    /// The camera poses (camera from base) of both views.
    pub(super) fn poses(&self) -> Option<[Pose; 2]> {
        let (Ok(a), Ok(b)) = (
            self.rig.cam_from_base(View::Left),
            self.rig.cam_from_base(View::Right),
        ) else {
            return None;
        };
        Some([a, b])
    }

    /// Image residuals of parameters `x`, with their weights' square roots applied.
    pub(super) fn residuals(
        &self,
        x: &Vector3<f64>,
        measures: &[ViewMeasure],
        out: &mut Vec<f64>,
    ) -> bool {
        let Some(poses) = self.poses() else {
            return false;
        };
        self.residuals_with(&poses, x, measures, out)
    }

    /// Image residuals (edges, tips; px, weighted) of configuration `q` seen through
    /// the given camera poses (camera from base), with [`Width::Free`] the edges'
    /// common outward offset taken out as the frame fit takes it — the base frame
    /// registration moves the base and calls this.
    pub(crate) fn residuals_for_base(
        &self,
        left_from_base: &Pose,
        q: &Configuration,
        measures: &[ViewMeasure],
        width: Width,
        out: &mut Vec<f64>,
    ) -> bool {
        let poses = [*left_from_base, self.rig.right_from_left * left_from_base];
        let ok = self.residuals_with(&poses, &to_params(q), measures, out);
        // As the frame fit reads the width ([`super::refine`]): a base registered
        // with the width fixed would stand nearer or farther to match it.
        if ok && width != Width::Held && self.fits_free_width() {
            super::width::remove_width_offset(&super::width::WidthGroup::of(measures), out, None);
        }
        ok
    }

    fn residuals_with(
        &self,
        poses: &[Pose; 2],
        x: &Vector3<f64>,
        measures: &[ViewMeasure],
        out: &mut Vec<f64>,
    ) -> bool {
        out.clear();
        let q = from_params(x);
        if !(q.length_mm > 1.0) {
            return false;
        }
        let frames: [ArcFrame; MODEL_SAMPLES + 1] = arc_frames_array(&q);
        for (view, m) in View::BOTH.into_iter().zip(measures) {
            let pose = poses[view.index()];
            let Some(sil) = self.silhouettes(&frames, view, &pose) else {
                return false;
            };
            let lines = sil.polylines();
            let mut hints = [0usize; 2];
            for e in &m.edges {
                let which = if e.side < 0.0 { 0 } else { 1 };
                out.push(lines[which].signed_distance(&e.px, &mut hints[which]) * e.sqrt_weight);
            }
            if let Some(t) = m.tip {
                // Along the axis only, from the end's outline where the tip lies across
                // it: across the axis the edges already constrain the arc, and the
                // measured tip's lateral position is as uncertain as the axis direction.
                let Some(r) = self.tip_residual_pose(&q, view, &pose, &t, m.tip_near) else {
                    return false;
                };
                out.push(r * m.tip_residual_scale());
            }
        }
        // The rims' edges come after both views' edges and tips, so that what
        // indexes those per view stays as it is.
        for (view, m) in View::BOTH.into_iter().zip(measures) {
            if m.rim.is_empty() {
                continue;
            }
            let Some(rim) = self.rim_outline(&q, view, &poses[view.index()]) else {
                return false;
            };
            let poly = Polyline::new(&rim.points);
            for e in &m.rim {
                out.push(rim.distance_px(&poly, &e.px) * e.sqrt_weight);
            }
        }
        true
    }

    /// [`Self::residuals`] at `x` and their derivatives by its three parameters
    /// (`jac`, one row per residual): the edges' from how the silhouettes' vertices
    /// move with each parameter (one forward step of `steps` each) through the foot
    /// of each edge on its segment, so that the edges are searched for once, not
    /// once per parameter; the tips' and rims' by forward differences (the rim's
    /// points are placed round it from the bending plane, which turns freely near
    /// straight: their rates there are the ring's turning, not its motion).
    pub(super) fn residuals_jacobian(
        &self,
        x: &Vector3<f64>,
        measures: &[ViewMeasure],
        steps: &[f64; 3],
        out: &mut Vec<f64>,
        jac: &mut Vec<Vector3<f64>>,
    ) -> bool {
        let Some(poses) = self.poses() else {
            return false;
        };
        out.clear();
        jac.clear();
        let q = from_params(x);
        let moved: [Configuration; 3] = std::array::from_fn(|k| {
            let mut xk = *x;
            xk[k] += steps[k];
            from_params(&xk)
        });
        if !(q.length_mm > 1.0) || moved.iter().any(|m| !(m.length_mm > 1.0)) {
            return false;
        }
        let frames: [ArcFrame; MODEL_SAMPLES + 1] = arc_frames_array(&q);
        let moved_frames: [[ArcFrame; MODEL_SAMPLES + 1]; 3] =
            std::array::from_fn(|k| arc_frames_array(&moved[k]));
        for (view, m) in View::BOTH.into_iter().zip(measures) {
            let pose = poses[view.index()];
            let Some(sil) = self.silhouettes(&frames, view, &pose) else {
                return false;
            };
            let mut shifted = [[[Vector2::zeros(); MODEL_SAMPLES + 1]; 2]; 3];
            for (k, f) in moved_frames.iter().enumerate() {
                let Some(s) = self.silhouettes(f, view, &pose) else {
                    return false;
                };
                let s = s.ordered_as(&sil);
                for (rates, (now, base)) in
                    shifted[k].iter_mut().zip(s.lines.iter().zip(&sil.lines))
                {
                    for (d, (a, b)) in rates.iter_mut().zip(now.iter().zip(base)) {
                        *d = (a - b) / steps[k];
                    }
                }
            }
            let lines = sil.polylines();
            let mut hints = [0usize; 2];
            for e in &m.edges {
                let which = if e.side < 0.0 { 0 } else { 1 };
                let Some(foot) = lines[which].nearest(&e.px, &mut hints[which]) else {
                    out.push(0.0);
                    jac.push(Vector3::zeros());
                    continue;
                };
                out.push(foot.signed_px * e.sqrt_weight);
                let n = foot.normal();
                let (i, t) = (foot.segment, foot.t);
                jac.push(Vector3::from_fn(|k, _| {
                    let rate = shifted[k][which][i] * (1.0 - t) + shifted[k][which][i + 1] * t;
                    -n.dot(&rate) * e.sqrt_weight
                }));
            }
            if let Some(t) = m.tip {
                let Some(r) = self.tip_residual_pose(&q, view, &pose, &t, m.tip_near) else {
                    return false;
                };
                let mut row = Vector3::zeros();
                for (k, mq) in moved.iter().enumerate() {
                    let Some(rk) = self.tip_residual_pose(mq, view, &pose, &t, m.tip_near) else {
                        return false;
                    };
                    row[k] = (rk - r) / steps[k] * m.tip_residual_scale();
                }
                out.push(r * m.tip_residual_scale());
                jac.push(row);
            }
        }
        for (view, m) in View::BOTH.into_iter().zip(measures) {
            if m.rim.is_empty() {
                continue;
            }
            let pose = &poses[view.index()];
            let Some(rim) = self.rim_outline(&q, view, pose) else {
                return false;
            };
            let mut rims = Vec::with_capacity(3);
            for mq in &moved {
                let Some(r) = self.rim_outline(mq, view, pose) else {
                    return false;
                };
                rims.push(r);
            }
            let poly = Polyline::new(&rim.points);
            let polys: Vec<Polyline> = rims.iter().map(|r| Polyline::new(&r.points)).collect();
            for e in &m.rim {
                let d = rim.distance_px(&poly, &e.px);
                out.push(d * e.sqrt_weight);
                jac.push(Vector3::from_fn(|k, _| {
                    (rims[k].distance_px(&polys[k], &e.px) - d) / steps[k] * e.sqrt_weight
                }));
            }
        }
        true
    }

    /// Both silhouette lines of the arc sampled at `frames` in `view`: the axis ± r
    /// across the viewing ray, projected.
    fn silhouettes(
        &self,
        frames: &[ArcFrame; MODEL_SAMPLES + 1],
        view: View,
        pose: &Pose,
    ) -> Option<Silhouettes> {
        let cam = self.rig.camera(view);
        let r_mm = self.model.robot().outer_radius_mm;
        let centre_base = pose.inverse().translation.vector;
        // The axis is projected only around the middle sample, where it tells
        // which silhouette lies on which side of it.
        let k = frames.len() / 2;
        let mut mid = [Vector2::zeros(); 3];
        let mut sil = [[Vector2::zeros(); MODEL_SAMPLES + 1]; 2];
        for (i, f) in frames.iter().enumerate() {
            let p = &f.point_mm;
            if i + 1 >= k && i <= k + 1 {
                mid[i + 1 - k] = cam.project(&pose.apply(p))?;
            }
            let t = f.tangent;
            let u = t.cross(&(p - centre_base));
            let un = u.norm();
            if un < 1e-12 {
                return None;
            }
            let u = u / un;
            sil[0][i] = cam.project(&pose.apply(&(p + u * r_mm)))?;
            sil[1][i] = cam.project(&pose.apply(&(p - u * r_mm)))?;
        }
        // Which projected silhouette lies on which side of the projected axis.
        let along = mid[2] - mid[0];
        let s0 = along.x * (sil[0][k].y - mid[1].y) - along.y * (sil[0][k].x - mid[1].x);
        let swapped = !(s0 < 0.0);
        if swapped {
            sil.swap(0, 1);
        }
        Some(Silhouettes {
            lines: sil,
            swapped,
        })
    }

    /// The projected rim of the end face of `q` in `view` seen through `pose`.
    pub(super) fn rim_outline(
        &self,
        q: &Configuration,
        view: View,
        pose: &Pose,
    ) -> Option<RimOutline> {
        let RimRing { centre_px, points } = self.rim_ring(q, view, pose)?;
        let points = points.to_vec();
        let poly = Polyline::new(&points);
        let widest = points
            .iter()
            .max_by(|a, b| (*a - centre_px).norm().total_cmp(&(*b - centre_px).norm()))?;
        let far = centre_px + (widest - centre_px) * 2.0;
        let outward_sign = poly.signed_distance(&far, &mut 0).signum();
        Some(RimOutline {
            centre_px,
            points,
            outward_sign,
        })
    }

    /// The projected end face of `q` in `view` seen through `pose`.
    fn rim_ring(&self, q: &Configuration, view: View, pose: &Pose) -> Option<RimRing> {
        let tip = self.tip_axis(q, view, pose)?;
        self.rim_ring_at(&tip, view, pose)
    }

    /// [`Self::rim_ring`] round the tip frame and centre already projected.
    fn rim_ring_at(&self, tip: &TipAxis, view: View, pose: &Pose) -> Option<RimRing> {
        let cam = self.rig.camera(view);
        let tipf = &tip.frame;
        let centre_px = tip.centre_px;
        let r_mm = self.model.robot().outer_radius_mm;
        let mut ring = [Vector2::zeros(); RIM_OUTLINE_SAMPLES + 1];
        for (k, (sn, cs)) in rim_outline_unit().iter().enumerate() {
            let rim = tipf.point_mm + (tipf.normal * *cs + tipf.binormal * *sn) * r_mm;
            ring[k] = cam.project(&pose.apply(&rim))?;
        }
        ring[RIM_OUTLINE_SAMPLES] = ring[0];
        Some(RimRing {
            centre_px,
            points: ring,
        })
    }

    /// [`Self::tip_residual_pose`] through the rig's own pose of `view`.
    pub(super) fn tip_residual_px(
        &self,
        q: &Configuration,
        view: View,
        measured: &Vector2<f64>,
        near: bool,
    ) -> Option<f64> {
        let pose = self.rig.cam_from_base(view).ok()?;
        self.tip_residual_pose(q, view, &pose, measured, near)
    }

    /// Where the end of `q` appears in `view` seen through `pose`.
    pub(super) fn tip_geometry(
        &self,
        q: &Configuration,
        view: View,
        pose: &Pose,
    ) -> Option<TipGeometry> {
        let tip = self.tip_axis(q, view, pose)?;
        self.tip_geometry_at(&tip, view, pose)
    }

    /// The tip's frame, its projected centre and the projected axis direction there
    /// (from the model's last sample before the end): all the curved end's residual
    /// needs of [`TipGeometry`].
    fn tip_axis(&self, q: &Configuration, view: View, pose: &Pose) -> Option<TipAxis> {
        let cam = self.rig.camera(view);
        let frame = arc_frame(q, q.length_mm);
        let centre_px = cam.project(&pose.apply(&frame.point_mm))?;
        let before = cam.project(&pose.apply(&arc_point(
            q,
            q.length_mm * (1.0 - 1.0 / MODEL_SAMPLES as f64),
        )))?;
        let along = (centre_px - before).try_normalize(1e-12)?;
        Some(TipAxis {
            frame,
            centre_px,
            along,
        })
    }

    /// [`Self::tip_geometry`] from the tip's axis already projected.
    fn tip_geometry_at(&self, tip: &TipAxis, view: View, pose: &Pose) -> Option<TipGeometry> {
        let cam = self.rig.camera(view);
        let tipf = &tip.frame;
        let tip_cam = pose.apply(&tipf.point_mm);
        let tip_px = tip.centre_px;
        let dir = tip.along;
        let r_mm = self.model.robot().outer_radius_mm;
        let mut reach = [0.0; RIM_SAMPLES];
        let mut all_projected = true;
        for (d, (sn, cs)) in reach.iter_mut().zip(RIM_UNIT) {
            let rim = tipf.point_mm + (tipf.normal * cs + tipf.binormal * sn) * r_mm;
            match cam.project(&pose.apply(&rim)) {
                Some(px) => *d = (px - tip_px).dot(&dir),
                None => all_projected = false,
            }
        }
        let (beyond, before) = if all_projected {
            rim_extremes(&reach)
        } else {
            let max = reach.iter().fold(0.0f64, |m, d| m.max(*d));
            let min = reach.iter().fold(0.0f64, |m, d| m.min(*d));
            (max, -min)
        };
        Some(TipGeometry {
            centre_px: tip_px,
            along: dir,
            beyond_px: beyond,
            before_px: before,
            // In camera coordinates the camera is the origin.
            towards_camera: (pose.rotation * tipf.tangent).dot(&-tip_cam) > 0.0,
        })
    }

    /// [`Self::tip_geometry`] through the rig's own pose of `view`.
    pub(super) fn tip_geometry_in_rig(&self, q: &Configuration, view: View) -> Option<TipGeometry> {
        let pose = self.rig.cam_from_base(view).ok()?;
        self.tip_geometry(q, view, &pose)
    }

    /// Measured minus predicted end along the projected tip direction (px): the far
    /// rim (where the outline ends, whether the face is seen face-on, edge-on or from
    /// behind) or, for `near`, the near rim of a face seen from the front; each at
    /// the measured point's place across the axis ([`Self::outline_offset_px`]).
    fn tip_residual_pose(
        &self,
        q: &Configuration,
        view: View,
        pose: &Pose,
        measured: &Vector2<f64>,
        near: bool,
    ) -> Option<f64> {
        let tip = self.tip_axis(q, view, pose)?;
        let capped = self.model.robot().tip_cap_mm.is_some();
        if !capped {
            if let Some(d) = self.outline_offset_px(&tip, view, pose, measured, near) {
                return Some(d);
            }
        }
        let g = self.tip_geometry_at(&tip, view, pose)?;
        let predicted = g.outline_end(near, capped);
        Some((measured - predicted).dot(&g.along))
    }

    /// How far (px) `measured` lies past the outline's end along the axis, the end
    /// taken at the measured point's place across the axis: the rim's far half is
    /// the outline's end (for `near`, its near half, where a dim face seen from the
    /// front cuts into the body), and a tip found off the axis (the search runs along
    /// the fitted axis, which seen end-on can point well away from the true one) is a
    /// point of that curved end, not an end short of its vertex. Side-on the half rim
    /// is a short arc across the axis and this is the offset from its vertex. `None`
    /// where the rim cannot be projected.
    fn outline_offset_px(
        &self,
        tip: &TipAxis,
        view: View,
        pose: &Pose,
        measured: &Vector2<f64>,
        near: bool,
    ) -> Option<f64> {
        let RimRing { centre_px, points } = self.rim_ring_at(tip, view, pose)?;
        let along = tip.along;
        let across = Vector2::new(-along.y, along.x);
        // Rim points in (along, across) from the face's centre, the near half's
        // along negated: either half's reach is then the farthest it extends.
        let side = if near { -1.0 } else { 1.0 };
        let local = |p: &Vector2<f64>| {
            let d = p - centre_px;
            (side * d.dot(&along), d.dot(&across))
        };
        let ring = points.map(|p| local(&p));
        let (m_along, m_across) = local(measured);
        // The half's reach at the measured point's place across the axis: the
        // farthest its segments reach there (their upper envelope), or at its
        // nearest side beyond them.
        let mut reach: Option<f64> = None;
        let mut nearest = (f64::MAX, 0.0);
        for w in ring.windows(2) {
            let ((a0, c0), (a1, c1)) = (w[0], w[1]);
            if a0 < 0.0 && a1 < 0.0 {
                continue;
            }
            for (a, c) in [(a0, c0), (a1, c1)] {
                let off = (c - m_across).abs();
                if a >= 0.0 && off < nearest.0 {
                    nearest = (off, a);
                }
            }
            let (lo, hi) = if c0 <= c1 { (c0, c1) } else { (c1, c0) };
            if m_across >= lo && m_across <= hi && hi > lo {
                let a = a0 + (a1 - a0) * (m_across - c0) / (c1 - c0);
                reach = Some(reach.map_or(a, |r: f64| r.max(a)));
            }
        }
        let reach = reach.unwrap_or(nearest.1).max(0.0);
        Some(side * (m_along - reach))
    }
}

/// The largest and (negated) smallest value of the periodic function sampled at
/// `reach` (evenly round the circle): of its trigonometric interpolant, by Newton's
/// method from the first harmonic's peak and trough, never below the samples'.
fn rim_extremes(reach: &[f64; RIM_SAMPLES]) -> (f64, f64) {
    const HARMONICS: usize = RIM_SAMPLES / 2;
    let (mut c, mut s) = ([0.0; HARMONICS + 1], [0.0; HARMONICS + 1]);
    for (k, d) in reach.iter().enumerate() {
        for h in 0..=HARMONICS {
            let (sn, cs) = RIM_UNIT[(h * k) % RIM_SAMPLES];
            c[h] += d * cs;
            s[h] += d * sn;
        }
    }
    let n = RIM_SAMPLES as f64;
    for h in 0..=HARMONICS {
        // The mean and the alternating (Nyquist) term count once, the others twice.
        let w = if h == 0 || h == HARMONICS {
            1.0 / n
        } else {
            2.0 / n
        };
        c[h] *= w;
        s[h] *= w;
    }
    // The value and its first two derivatives at `a`; cos ha and sin ha by the
    // angle-addition recurrence from cos a and sin a.
    let value = |a: f64| -> [f64; 3] {
        let (s1, c1) = a.sin_cos();
        let (mut sn, mut cs) = (0.0, 1.0);
        let mut v = [c[0], 0.0, 0.0];
        for h in 1..=HARMONICS {
            (sn, cs) = (sn * c1 + cs * s1, cs * c1 - sn * s1);
            let hf = h as f64;
            v[0] += c[h] * cs + s[h] * sn;
            v[1] += hf * (s[h] * cs - c[h] * sn);
            v[2] -= hf * hf * (c[h] * cs + s[h] * sn);
        }
        v
    };
    let peak = s[1].atan2(c[1]);
    let extreme = |start: f64, sign: f64| {
        let mut a = start;
        for _ in 0..4 {
            let [_, d1, d2] = value(a);
            // Stop where the function is not curved the extreme's way.
            if !(sign * d2 < 0.0) {
                break;
            }
            a -= d1 / d2;
        }
        sign * value(a)[0]
    };
    let sampled_max = reach.iter().fold(f64::MIN, |m, d| m.max(*d));
    let sampled_min = reach.iter().fold(f64::MAX, |m, d| m.min(*d));
    let max = extreme(peak, 1.0).max(sampled_max).max(0.0);
    let min = (-extreme(peak + std::f64::consts::PI, -1.0))
        .min(sampled_min)
        .min(0.0);
    (max, -min)
}

/// A polyline with its segments' directions and squared lengths computed once:
/// every edge of a view is measured against the same two silhouettes.
/// The segments are held in `S`: a `Vec`, or an array on the stack where the
/// count is fixed (the silhouettes, at every evaluation of the fit).
pub struct Polyline<S = Vec<Segment>> {
    segments: S,
}

/// One segment: its start, its direction (end − start) and that direction's
/// squared length (0 for a degenerate segment, which is skipped).
#[derive(Clone, Copy)]
pub struct Segment {
    a: Vector2<f64>,
    d: Vector2<f64>,
    l2: f64,
}

impl Segment {
    const EMPTY: Segment = Segment {
        a: Vector2::new(0.0, 0.0),
        d: Vector2::new(0.0, 0.0),
        l2: 0.0,
    };

    fn between(a: Vector2<f64>, b: Vector2<f64>) -> Self {
        let d = b - a;
        let l2 = d.norm_squared();
        Segment {
            a,
            d,
            l2: if l2 < 1e-18 { 0.0 } else { l2 },
        }
    }
}

impl Polyline {
    pub fn new(points: &[Vector2<f64>]) -> Self {
        Polyline {
            segments: points
                .windows(2)
                .map(|w| Segment::between(w[0], w[1]))
                .collect(),
        }
    }
}

impl<const N: usize> Polyline<[Segment; N]> {
    /// The polyline through `N + 1` points, on the stack.
    pub fn on_stack(points: &[Vector2<f64>]) -> Self {
        let mut segments = [Segment::EMPTY; N];
        for (s, w) in segments.iter_mut().zip(points.windows(2)) {
            *s = Segment::between(w[0], w[1]);
        }
        Polyline { segments }
    }
}

impl<S: AsRef<[Segment]>> Polyline<S> {
    /// Signed distance from `p` to the polyline (positive on its left), searching
    /// near `hint` (the segment of the previous, neighbouring point) and updating
    /// it; points come ordered along the curve, so the search stays local — and
    /// widens while the nearest segment is at its edge (after a gap in the points,
    /// a fixed window would measure them against a segment behind them).
    pub fn signed_distance(&self, p: &Vector2<f64>, hint: &mut usize) -> f64 {
        self.nearest(p, hint).map_or(0.0, |f| f.signed_px)
    }

    /// Where [`Self::signed_distance`] measures from: the nearest segment, the
    /// foot's place on it and the signed distance; `None` for a polyline of
    /// degenerate segments only.
    pub fn nearest(&self, p: &Vector2<f64>, hint: &mut usize) -> Option<Foot> {
        const BACK: usize = 1;
        const AHEAD: usize = 3;
        let segments = self.segments.as_ref();
        let n = segments.len();
        // Squared distance to segment `j` and the offset from its nearest point.
        let seg = |j: usize| -> Option<(f64, Vector2<f64>, f64)> {
            let s = segments.get(j).filter(|s| s.l2 != 0.0)?;
            // The foot clamped to the segment, dividing only where it falls inside:
            // elsewhere the clamp gives 0 or 1 whatever the quotient.
            let along = (p - s.a).dot(&s.d);
            let t = if along <= 0.0 {
                0.0
            } else if along >= s.l2 {
                1.0
            } else {
                along / s.l2
            };
            let v = p - (s.a + s.d * t);
            Some((v.norm_squared(), v, t))
        };
        let (mut lo, mut hi) = if *hint == 0 {
            (0, n)
        } else {
            (hint.saturating_sub(BACK), (*hint + AHEAD).min(n))
        };
        let mut best = (f64::MAX, Vector2::zeros(), *hint, 0.0);
        let consider = |j: usize, best: &mut (f64, Vector2<f64>, usize, f64)| {
            if let Some((d2, v, t)) = seg(j) {
                if d2 < best.0 {
                    *best = (d2, v, j, t);
                }
            }
        };
        for j in lo..hi {
            consider(j, &mut best);
        }
        // The nearest segment at the window's edge: the point may lie beyond it
        // (after a gap in the edges); widen the window that way while it gets nearer.
        while best.2 + 1 == hi && hi < n {
            let before = best.0;
            consider(hi, &mut best);
            hi += 1;
            if best.0 >= before {
                break;
            }
        }
        while best.2 == lo && lo > 0 {
            let before = best.0;
            lo -= 1;
            consider(lo, &mut best);
            if best.0 >= before {
                break;
            }
        }
        *hint = best.2.max(1);
        let s = segments.get(best.2).filter(|_| best.0 < f64::MAX)?;
        let v = best.1;
        let dist = best.0.sqrt();
        let left = s.d.x * v.y - s.d.y * v.x >= 0.0;
        Some(Foot {
            segment: best.2,
            t: best.3,
            signed_px: if left { dist } else { -dist },
            offset: v,
            direction: s.d,
        })
    }
}

/// The nearest point of a polyline to a point `p`, as [`Polyline::nearest`] finds it.
#[derive(Debug, Clone, Copy)]
pub struct Foot {
    /// The segment, from vertex `segment` to `segment + 1`.
    pub segment: usize,
    /// The foot's place on it, 0 at its start, 1 at its end.
    pub t: f64,
    /// Signed distance (px), positive on the polyline's left.
    pub signed_px: f64,
    /// `p` − foot.
    offset: Vector2<f64>,
    /// The segment's end − start.
    direction: Vector2<f64>,
}

impl Foot {
    /// The unit direction in which `p` moving raises the signed distance: moving
    /// the foot by δ changes it by −normal · δ.
    pub fn normal(&self) -> Vector2<f64> {
        let dist = self.signed_px.abs();
        if dist > 1e-12 {
            self.offset * (self.signed_px.signum() / dist)
        } else {
            Vector2::new(-self.direction.y, self.direction.x) / self.direction.norm().max(1e-300)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fit's Jacobian from the silhouettes' and rim's vertex rates against
    /// central differences of the residuals themselves, on both views' edges, tips
    /// and rim edges read a little off a bent tube's outline.
    #[test]
    fn the_model_jacobian_matches_central_differences_of_the_residuals() {
        use super::super::measure::{RimEdge, WeightedEdge};
        use crate::model::{LoadModel, Robot};
        use crate::twin::RigSpec;
        let pipe = Pipeline::new(
            RigSpec::default().build(),
            LoadModel::new(Robot::paper(4)),
            super::super::PipelineOptions::default(),
        )
        .unwrap();
        let poses = pipe.poses().unwrap();
        let truth = Configuration::from_degrees(40.0, 30.0, 157.0);
        let frames: [ArcFrame; MODEL_SAMPLES + 1] = arc_frames_array(&truth);
        let measures: Vec<ViewMeasure> = View::BOTH
            .into_iter()
            .map(|view| {
                let pose = poses[view.index()];
                let sil = pipe.silhouettes(&frames, view, &pose).unwrap();
                let mut edges = Vec::new();
                for i in (2..MODEL_SAMPLES - 2).step_by(3) {
                    for (side, line) in sil.lines.iter().enumerate() {
                        let off = 0.3 * (i as f64).sin();
                        edges.push(WeightedEdge {
                            px: line[i] + Vector2::new(off, -0.5 * off),
                            side: if side == 0 { -1.0 } else { 1.0 },
                            sqrt_weight: 0.8,
                        });
                    }
                }
                let g = pipe.tip_geometry(&truth, view, &pose).unwrap();
                let rim = pipe.rim_outline(&truth, view, &pose).unwrap();
                let rim_edges = (0..RIM_OUTLINE_SAMPLES)
                    .step_by(5)
                    .map(|j| RimEdge {
                        px: rim.points[j] * 0.97 + rim.centre_px * 0.03 + Vector2::new(0.2, 0.1),
                        outward: Vector2::x(),
                        sqrt_weight: 0.7,
                    })
                    .collect();
                ViewMeasure {
                    edges,
                    tip: Some(g.outline_end(false, false) + g.along * 0.4),
                    tip_near: false,
                    tip_sw: 1.0,
                    tip_faint: false,
                    g90: 40.0,
                    rim: rim_edges,
                }
            })
            .collect();
        let x = to_params(&truth) + Vector3::new(0.004, -0.003, 0.4);
        let (mut r, mut jac) = (Vec::new(), Vec::new());
        assert!(pipe.residuals_jacobian(&x, &measures, &[1e-6, 1e-6, 1e-4], &mut r, &mut jac));
        let mut plain = Vec::new();
        assert!(pipe.residuals_with(&poses, &x, &measures, &mut plain));
        assert_eq!(r, plain);
        assert_eq!(jac.len(), r.len());
        let h = [1e-5, 1e-5, 1e-3];
        let (mut up, mut down) = (Vec::new(), Vec::new());
        for k in 0..3 {
            let step = Vector3::from_fn(|i, _| if i == k { h[k] } else { 0.0 });
            assert!(pipe.residuals_with(&poses, &(x + step), &measures, &mut up));
            assert!(pipe.residuals_with(&poses, &(x - step), &measures, &mut down));
            let scale = jac.iter().map(|row| row[k].abs()).fold(0.0, f64::max);
            for (i, row) in jac.iter().enumerate() {
                let want = (up[i] - down[i]) / (2.0 * h[k]);
                // Forward steps of 1e-6 rad / 1e-4 mm leave ~1e-4 of the largest rate.
                assert!(
                    (row[k] - want).abs() <= 2e-3 * scale,
                    "residual {i} of {}, parameter {k}: {} against {want} (largest {scale})",
                    r.len(),
                    row[k]
                );
            }
        }
    }

    #[test]
    fn the_rim_extremes_from_eight_samples_match_a_dense_search() {
        // A face seen 12 px deep, its nearer half larger (a second harmonic of
        // perspective's size, r / depth ≈ 2 %) and a little third harmonic.
        let f = |a: f64| {
            12.0 * (a - 0.3).cos() + 0.25 * (2.0 * a + 1.0).cos() + 0.01 * (3.0 * a).sin() + 0.05
        };
        let samples: [f64; RIM_SAMPLES] =
            std::array::from_fn(|k| f(k as f64 / RIM_SAMPLES as f64 * std::f64::consts::TAU));
        let (beyond, before) = rim_extremes(&samples);
        let dense: Vec<f64> = (0..36_000)
            .map(|k| f(k as f64 * 1e-2_f64.to_radians()))
            .collect();
        let max = dense.iter().cloned().fold(f64::MIN, f64::max);
        let min = dense.iter().cloned().fold(f64::MAX, f64::min);
        assert!((beyond - max).abs() < 1e-3, "{beyond} vs {max}");
        assert!((before + min).abs() < 1e-3, "{before} vs {}", -min);
        // The table of the samples' angles is k · 45°'s sine and cosine.
        for (k, (sn, cs)) in RIM_UNIT.iter().enumerate() {
            let (want_s, want_c) = (k as f64 * std::f64::consts::FRAC_PI_4).sin_cos();
            assert!(
                (sn - want_s).abs() < 1e-15 && (cs - want_c).abs() < 1e-15,
                "{k}"
            );
        }
        // Side-on, the face has no depth: nothing beyond the sampled values.
        let (b, f) = rim_extremes(&[0.0; RIM_SAMPLES]);
        assert_eq!((b, f), (0.0, 0.0));
    }

    #[test]
    fn params_round_trip_and_straight_has_phi_zero() {
        let q = Configuration::from_degrees(37.0, 250.0, 151.0);
        let back = from_params(&to_params(&q));
        assert!((back.theta_rad - q.theta_rad).abs() < 1e-15);
        assert!((back.phi_rad - q.phi_rad).abs() < 1e-12);
        assert_eq!(from_params(&Vector3::new(0.0, 0.0, 160.0)).phi_rad, 0.0);
    }

    #[test]
    fn signed_distance_to_a_polyline_is_exact_and_follows_hints_past_gaps() {
        // A quarter circle of radius 100 sampled every 1°; points 2 px inside/outside.
        let poly: Vec<Vector2<f64>> = (0..=90)
            .map(|d| {
                let a = (d as f64).to_radians();
                Vector2::new(100.0 * a.cos(), 100.0 * a.sin())
            })
            .collect();
        let poly = Polyline::new(&poly);
        let mut hint = 0;
        for d in [5.5f64, 6.5, 40.5, 80.5] {
            // The jump from 6.5° to 40.5° is a gap the search must widen across.
            let a = d.to_radians();
            let inside = Vector2::new(98.0 * a.cos(), 98.0 * a.sin());
            let got = poly.signed_distance(&inside, &mut hint);
            // Chord sagitta at 1° spacing: 100 (1 − cos 0.5°) ≈ 0.0038 px.
            assert!((got.abs() - 2.0).abs() < 0.005, "at {d}°: {got}");
            // The polyline runs counter-clockwise: inside lies on its left.
            assert!(got > 0.0, "at {d}°: {got}");
            assert!(
                (hint as f64 - d.floor()).abs() <= 1.0,
                "hint {hint} at {d}°"
            );
        }
    }
}

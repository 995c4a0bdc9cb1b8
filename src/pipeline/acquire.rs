//! Finding the catheter when it is not where the base projects (a base frame off by
//! millimetres, a new rig): a search for the tube near the projected start, and the
//! distance from the projection to the catheter for the frame's report.

use super::{Pipeline, TraceStart, MAX_STATIONS};
use crate::vision::centreline::{trace, Centreline, GreyView, TraceFailure};
use nalgebra::Vector2;

/// How far the search reaches from the projected start: this many expected tube
/// widths to either side across the predicted axis, and along it (both ways).
pub const SEARCH_ACROSS_WIDTHS: f64 = 6.0;
pub const SEARCH_ALONG_WIDTHS: f64 = 4.0;
/// Search grid spacing (widths): a tube is found from anywhere within its width.
const SEARCH_STEP_WIDTHS: f64 = 0.5;
/// A trace found by the search must be this long (stations) and start heading
/// within this angle of the predicted axis: a catheter leaves its mount along it.
const MIN_FOUND_STATIONS: usize = 10;
const MAX_HEADING_DEG: f64 = 35.0;

/// The trace of one view and how far its start lies from the base's projection.
pub(super) struct Acquired {
    pub line: Centreline,
    pub offset_px: f64,
}

impl Pipeline {
    /// Traces one view from the base's projection, or, where no tube starts there,
    /// from the nearest place within the search reach where one does; stations
    /// `step_px` apart.
    pub(super) fn acquire(
        &self,
        g: &GreyView,
        start: &TraceStart,
        step_px: f64,
    ) -> Result<Acquired, TraceFailure> {
        let run =
            |at: Vector2<f64>| trace(g, at, start.along, start.width_px, step_px, MAX_STATIONS);
        match run(start.at_px) {
            Ok(line) => {
                let offset_px = offset_from(start, &line);
                Ok(Acquired { line, offset_px })
            }
            Err(TraceFailure::BaseNotInView) => Err(TraceFailure::BaseNotInView),
            Err(TraceFailure::NoCatheter) => self.search(start, &run),
        }
    }

    fn search(
        &self,
        start: &TraceStart,
        run: &dyn Fn(Vector2<f64>) -> Result<Centreline, TraceFailure>,
    ) -> Result<Acquired, TraceFailure> {
        let across = Vector2::new(-start.along.y, start.along.x);
        let w = start.width_px;
        let n_across = (SEARCH_ACROSS_WIDTHS / SEARCH_STEP_WIDTHS) as i32;
        let n_along = (SEARCH_ALONG_WIDTHS / SEARCH_STEP_WIDTHS) as i32;
        let mut best: Option<Acquired> = None;
        // Nearest first: the first tube found at a distance is kept unless a longer
        // one is found at the same distance.
        let mut offsets: Vec<(i32, i32)> = (-n_along..=n_along)
            .flat_map(|j| (-n_across..=n_across).map(move |i| (i, j)))
            .collect();
        offsets.sort_by_key(|(i, j)| i * i + j * j);
        for (i, j) in offsets {
            let at = start.at_px
                + across * (i as f64 * SEARCH_STEP_WIDTHS * w)
                + start.along * (j as f64 * SEARCH_STEP_WIDTHS * w);
            let Ok(line) = run(at) else { continue };
            if !tube_like(start, &line) {
                continue;
            }
            let offset_px = offset_from(start, &line);
            if best.as_ref().is_some_and(|b| {
                b.offset_px < offset_px - 0.5 * w || b.line.points.len() >= line.points.len()
            }) {
                continue;
            }
            best = Some(Acquired { line, offset_px });
        }
        best.ok_or(TraceFailure::NoCatheter)
    }
}

/// Long enough and leaving along the predicted axis.
fn tube_like(start: &TraceStart, line: &Centreline) -> bool {
    let n = line.points.len();
    if n < MIN_FOUND_STATIONS {
        return false;
    }
    let k = (n - 1).min(8);
    let Some(dir) = (line.points[k] - line.points[0]).try_normalize(1e-9) else {
        return false;
    };
    dir.dot(&start.along) >= MAX_HEADING_DEG.to_radians().cos()
}

/// Distance (px) from the projected start to the traced tube's first centre, across
/// the predicted axis (the trace's first station lies across from where it started).
fn offset_from(start: &TraceStart, line: &Centreline) -> f64 {
    let Some(first) = line.points.first() else {
        return f64::NAN;
    };
    let across = Vector2::new(-start.along.y, start.along.x);
    (first - start.at_px).dot(&across).abs()
}

//! The left view annotated with what the pipeline found: the traced centreline
//! (green) and the fitted arc projected back (red), as JPEG — for the dashboard and
//! the MCAP export alike.

use crate::model::{arc_point, Configuration};
use crate::pipeline::Estimate;
use crate::vision::image::GreyFrame;
use crate::vision::io::{overlay_jpeg, OverlayLine};
use crate::vision::{Rig, View};

/// Points along the drawn arc.
const ARC_POINTS: usize = 60;

pub fn overlay(rig: &Rig, left: &GreyFrame, est: &Estimate) -> opencv::Result<Vec<u8>> {
    let arc: Vec<_> = match (est.theta_deg, est.length_mm) {
        (Some(th), Some(l)) => {
            let q = Configuration::from_degrees(th, est.phi_deg.unwrap_or(0.0), l);
            (0..=ARC_POINTS)
                .filter_map(|i| {
                    rig.project_base(View::Left, &arc_point(&q, l * i as f64 / ARC_POINTS as f64))
                })
                .collect()
        }
        _ => Vec::new(),
    };
    overlay_jpeg(
        left,
        &[
            OverlayLine {
                points_px: &est.centrelines[0],
                bgr: [0.0, 220.0, 0.0],
            },
            OverlayLine {
                points_px: &arc,
                bgr: [0.0, 0.0, 255.0],
            },
        ],
    )
}

//! The channels tendonscope publishes for robotics viewers, JSON-encoded on
//! Foxglove's well-known schemas, built once here for the MCAP file and the live
//! Foxglove WebSocket alike: the row on `/tendonscope/estimate`, the frames
//! `camera_left ← catheter_base ← catheter_tip` on `/tf`, the fitted tube as a
//! `foxglove.SceneUpdate`, and the left image with its overlay as a
//! `foxglove.CompressedImage`. Lengths in metres, as those viewers expect.

use crate::model::{arc_frame, arc_point, Configuration, Robot};
use crate::pipeline::{Estimate, Status};
use crate::vision::rig::View;
use crate::vision::Rig;
use base64::Engine;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde_json::{json, Value};

/// One published channel: topic, schema name, the fields its JSON schema requires.
pub struct ChannelSpec {
    pub topic: &'static str,
    pub schema: &'static str,
    required: &'static [&'static str],
}

impl ChannelSpec {
    /// A JSON schema that names its Foxglove type (viewers go by the name).
    pub fn json_schema(&self) -> Vec<u8> {
        serde_json::to_vec(&json!({
            "title": self.schema,
            "type": "object",
            "required": self.required,
        }))
        .unwrap_or_default()
    }
}

/// The channels, in the order of [`Channel`].
pub const CHANNELS: [ChannelSpec; 4] = [
    ChannelSpec {
        topic: "/tendonscope/estimate",
        schema: "tendonscope.Estimate",
        required: &["frame", "status"],
    },
    ChannelSpec {
        topic: "/tf",
        schema: "foxglove.FrameTransform",
        required: &[
            "timestamp",
            "parent_frame_id",
            "child_frame_id",
            "translation",
            "rotation",
        ],
    },
    ChannelSpec {
        topic: "/tendonscope/tube",
        schema: "foxglove.SceneUpdate",
        required: &["deletions", "entities"],
    },
    ChannelSpec {
        topic: "/tendonscope/left/overlay",
        schema: "foxglove.CompressedImage",
        required: &["timestamp", "frame_id", "data", "format"],
    },
];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    Estimate = 0,
    Transform = 1,
    Tube = 2,
    Image = 3,
}

/// One message for one channel, encoded.
pub struct ChannelMessage {
    pub channel: Channel,
    pub data: Vec<u8>,
}

/// Points along the drawn tube.
const TUBE_POINTS: usize = 30;

/// A frame's messages: its row (already JSON), the base's transform, and for a
/// measured frame the tip's and the tube; the overlay when given.
pub fn frame_messages(
    stamp_ns: u64,
    row_json: &[u8],
    e: &Estimate,
    rig: &Rig,
    robot: &Robot,
    overlay_jpeg: Option<&[u8]>,
) -> Vec<ChannelMessage> {
    let encode = |channel, v: Value| ChannelMessage {
        channel,
        data: serde_json::to_vec(&v).unwrap_or_default(),
    };
    let mut out = vec![ChannelMessage {
        channel: Channel::Estimate,
        data: row_json.to_vec(),
    }];
    let stamp = json!({"sec": stamp_ns / 1_000_000_000, "nsec": stamp_ns % 1_000_000_000});
    if let Ok(base) = rig.cam_from_base(View::Left) {
        let msg = transform(
            &stamp,
            "camera_left",
            "catheter_base",
            base.rotation.matrix(),
            &base.translation.vector,
        );
        out.push(encode(Channel::Transform, msg));
    }
    if let (Status::Ok, Some(theta), Some(length)) = (e.status, e.theta_deg, e.length_mm) {
        let q = Configuration::from_degrees(theta, e.phi_deg.unwrap_or(0.0), length);
        let tip = arc_frame(&q, q.length_mm);
        let msg = transform(
            &stamp,
            "catheter_base",
            "catheter_tip",
            &tip.rotation(),
            &tip.point_mm,
        );
        out.push(encode(Channel::Transform, msg));
        out.push(encode(Channel::Tube, tube(&stamp, &q, robot)));
    }
    if let Some(jpeg) = overlay_jpeg {
        let msg = json!({
            "timestamp": stamp,
            "frame_id": "camera_left",
            "format": "jpeg",
            "data": base64::engine::general_purpose::STANDARD.encode(jpeg),
        });
        out.push(encode(Channel::Image, msg));
    }
    out
}

/// A `foxglove.FrameTransform`: the child's pose in the parent (mm → m).
fn transform(
    stamp: &Value,
    parent: &str,
    child: &str,
    r: &Matrix3<f64>,
    t_mm: &Vector3<f64>,
) -> Value {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    json!({
        "timestamp": stamp,
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": {"x": t_mm.x * 1e-3, "y": t_mm.y * 1e-3, "z": t_mm.z * 1e-3},
        "rotation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w},
    })
}

/// The fitted arc as a line strip as thick as the catheter, in the base frame.
fn tube(stamp: &Value, q: &Configuration, robot: &Robot) -> Value {
    let points: Vec<Value> = (0..=TUBE_POINTS)
        .map(|k| {
            let p = arc_point(q, q.length_mm * k as f64 / TUBE_POINTS as f64);
            json!({"x": p.x * 1e-3, "y": p.y * 1e-3, "z": p.z * 1e-3})
        })
        .collect();
    let identity = json!({"position": {"x": 0, "y": 0, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}});
    json!({
        "deletions": [],
        "entities": [{
            "timestamp": stamp,
            "frame_id": "catheter_base",
            "id": "catheter",
            "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": false,
            "metadata": [],
            "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "triangles": [], "texts": [], "models": [],
            "lines": [{
                "type": 0,
                "pose": identity,
                "thickness": 2.0 * robot.outer_radius_mm * 1e-3,
                "scale_invariant": false,
                "points": points,
                "color": {"r": 0.35, "g": 0.55, "b": 0.9, "a": 0.8},
                "colors": [],
                "indices": [],
            }],
        }],
    })
}

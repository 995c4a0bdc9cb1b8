//! Results as MCAP for Foxglove, Lichtblick and other MCAP viewers, JSON-encoded on
//! Foxglove's well-known schemas: the row on `/tendonscope/estimate`, the frames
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
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("cannot create {path}: {source}")]
    Create {
        path: String,
        source: std::io::Error,
    },
    #[error("writing MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
}

/// Topics written, for users and tests.
pub const ESTIMATE_TOPIC: &str = "/tendonscope/estimate";
pub const TF_TOPIC: &str = "/tf";
pub const TUBE_TOPIC: &str = "/tendonscope/tube";
pub const IMAGE_TOPIC: &str = "/tendonscope/left/overlay";

/// Points along the drawn tube.
const TUBE_POINTS: usize = 30;

pub struct McapExport {
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    estimate: u16,
    tf: u16,
    tube: u16,
    image: u16,
    sequence: u32,
}

/// A JSON schema that names its Foxglove type; viewers recognise the name.
fn schema(title: &str, required: &[&str]) -> Vec<u8> {
    serde_json::to_vec(&json!({
        "title": title,
        "type": "object",
        "required": required,
    }))
    .unwrap_or_default()
}

impl McapExport {
    pub fn create(path: &Path) -> Result<McapExport, ExportError> {
        let file = std::fs::File::create(path).map_err(|source| ExportError::Create {
            path: path.display().to_string(),
            source,
        })?;
        let mut writer = mcap::Writer::new(BufWriter::new(file))?;
        let mut channel =
            |topic: &str, name: &str, required: &[&str]| -> Result<u16, ExportError> {
                let id = writer.add_schema(name, "jsonschema", &schema(name, required))?;
                Ok(writer.add_channel(id, topic, "json", &BTreeMap::new())?)
            };
        let estimate = channel(ESTIMATE_TOPIC, "tendonscope.Estimate", &["frame", "status"])?;
        let tf = channel(
            TF_TOPIC,
            "foxglove.FrameTransform",
            &[
                "timestamp",
                "parent_frame_id",
                "child_frame_id",
                "translation",
                "rotation",
            ],
        )?;
        let tube = channel(
            TUBE_TOPIC,
            "foxglove.SceneUpdate",
            &["deletions", "entities"],
        )?;
        let image = channel(
            IMAGE_TOPIC,
            "foxglove.CompressedImage",
            &["timestamp", "frame_id", "data", "format"],
        )?;
        Ok(McapExport {
            writer,
            estimate,
            tf,
            tube,
            image,
            sequence: 0,
        })
    }

    fn write(&mut self, channel: u16, stamp_ns: u64, msg: &Value) -> Result<(), ExportError> {
        let data = serde_json::to_vec(msg).unwrap_or_default();
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: self.sequence,
                log_time: stamp_ns,
                publish_time: stamp_ns,
            },
            &data,
        )?;
        Ok(())
    }

    /// One frame: its row, and for a measured frame the transforms and the tube;
    /// the overlay image when given.
    pub fn frame(
        &mut self,
        stamp_ns: u64,
        row: &Value,
        e: &Estimate,
        rig: &Rig,
        robot: &Robot,
        overlay_jpeg: Option<&[u8]>,
    ) -> Result<(), ExportError> {
        self.sequence += 1;
        self.write(self.estimate, stamp_ns, row)?;
        let stamp = json!({"sec": stamp_ns / 1_000_000_000, "nsec": stamp_ns % 1_000_000_000});
        if let Ok(base) = rig.cam_from_base(View::Left) {
            let msg = transform(
                &stamp,
                "camera_left",
                "catheter_base",
                base.rotation.matrix(),
                &base.translation.vector,
            );
            self.write(self.tf, stamp_ns, &msg)?;
        }
        let shape = match (e.status, e.theta_deg, e.length_mm) {
            (Status::Ok, Some(theta), Some(length)) => Some(Configuration::from_degrees(
                theta,
                e.phi_deg.unwrap_or(0.0),
                length,
            )),
            _ => None,
        };
        if let Some(q) = shape {
            let tip = arc_frame(&q, q.length_mm);
            let msg = transform(
                &stamp,
                "catheter_base",
                "catheter_tip",
                &tip.rotation(),
                &tip.point_mm,
            );
            self.write(self.tf, stamp_ns, &msg)?;
            self.write(self.tube, stamp_ns, &tube(&stamp, &q, robot))?;
        }
        if let Some(jpeg) = overlay_jpeg {
            let msg = json!({
                "timestamp": stamp,
                "frame_id": "camera_left",
                "format": "jpeg",
                "data": base64::engine::general_purpose::STANDARD.encode(jpeg),
            });
            self.write(self.image, stamp_ns, &msg)?;
        }
        Ok(())
    }

    pub fn finish(mut self) -> Result<(), ExportError> {
        self.writer.finish()?;
        Ok(())
    }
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

//! Results as an MCAP file for Foxglove, Lichtblick and other MCAP viewers: the
//! channels of [`super::foxglove`], JSON-encoded.

use super::foxglove::{frame_messages, CHANNELS};
use crate::model::Robot;
use crate::pipeline::Estimate;
use crate::vision::Rig;
use serde_json::Value;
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

pub struct McapExport {
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    /// MCAP channel ids, in the order of [`CHANNELS`].
    channels: Vec<u16>,
    sequence: u32,
}

impl McapExport {
    pub fn create(path: &Path) -> Result<McapExport, ExportError> {
        let file = std::fs::File::create(path).map_err(|source| ExportError::Create {
            path: path.display().to_string(),
            source,
        })?;
        let mut writer = mcap::Writer::new(BufWriter::new(file))?;
        let mut channels = Vec::with_capacity(CHANNELS.len());
        for c in &CHANNELS {
            let id = writer.add_schema(c.schema, "jsonschema", &c.json_schema())?;
            channels.push(writer.add_channel(id, c.topic, "json", &BTreeMap::new())?);
        }
        Ok(McapExport {
            writer,
            channels,
            sequence: 0,
        })
    }

    fn write(&mut self, channel: u16, stamp_ns: u64, data: &[u8]) -> Result<(), ExportError> {
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: self.sequence,
                log_time: stamp_ns,
                publish_time: stamp_ns,
            },
            data,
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
        let row = serde_json::to_vec(row).unwrap_or_default();
        for m in frame_messages(stamp_ns, &row, e, rig, robot, overlay_jpeg) {
            self.write(self.channels[m.channel as usize], stamp_ns, &m.data)?;
        }
        Ok(())
    }

    pub fn finish(mut self) -> Result<(), ExportError> {
        self.writer.finish()?;
        Ok(())
    }
}

//! The live Foxglove view: the `foxglove` crate's WebSocket server on its own port
//! (subprotocol `foxglove.sdk.v1`), publishing the channels of
//! [`crate::export::foxglove`] at the stream's rate — the overlay image at most
//! [`IMAGE_HZ`], since encoding it costs the pipeline thread a millisecond.

use crate::export::foxglove::{frame_messages, CHANNELS};
use crate::export::overlay::overlay;
use crate::model::Robot;
use crate::pipeline::Estimate;
use crate::vision::image::GreyFrame;
use crate::vision::Rig;
use foxglove::{
    Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle,
};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

/// Overlay images published per second, at most.
pub const IMAGE_HZ: f64 = 10.0;

pub struct FoxgloveLive {
    /// The server holds its context weakly: it lives here.
    _context: Arc<Context>,
    channels: Vec<Arc<RawChannel>>,
    /// Kept for the server's life (dropping it would not stop the server, but
    /// [`Self::stop`] needs it).
    server: Mutex<Option<WebSocketServerHandle>>,
    pub addr: SocketAddr,
    last_image_ns: Mutex<u64>,
}

impl FoxgloveLive {
    /// Starts the server on `bind` (port 0: an ephemeral one) with its own context,
    /// so that two services in one process do not share channels.
    pub async fn start(bind: SocketAddr) -> Result<FoxgloveLive, String> {
        let ctx = Context::new();
        let mut channels = Vec::with_capacity(CHANNELS.len());
        for c in &CHANNELS {
            let ch = ctx
                .channel_builder(c.topic)
                .message_encoding("json")
                .schema(Schema::new(c.schema, "jsonschema", c.json_schema()))
                .build_raw()
                .map_err(|e| format!("foxglove channel {}: {e}", c.topic))?;
            channels.push(ch);
        }
        let handle = WebSocketServer::new()
            .name("tendonscope")
            .context(&ctx)
            .bind(bind.ip().to_string(), bind.port())
            .start()
            .await
            .map_err(|e| format!("cannot start the Foxglove server on {bind}: {e}"))?;
        let addr = SocketAddr::new(bind.ip(), handle.port());
        Ok(FoxgloveLive {
            _context: ctx,
            channels,
            server: Mutex::new(Some(handle)),
            addr,
            last_image_ns: Mutex::new(0),
        })
    }

    /// Publishes one frame (its stream message as the row).
    pub fn publish(
        &self,
        stamp_ns: u64,
        row_json: &[u8],
        e: &Estimate,
        rig: &Rig,
        robot: &Robot,
        left: Option<&GreyFrame>,
    ) {
        let image_due = match self.last_image_ns.lock() {
            Ok(mut last) if stamp_ns.saturating_sub(*last) as f64 >= 1e9 / IMAGE_HZ => {
                *last = stamp_ns;
                true
            }
            _ => false,
        };
        let jpeg = left
            .filter(|_| image_due)
            .and_then(|l| overlay(rig, l, e).ok());
        for m in frame_messages(stamp_ns, row_json, e, rig, robot, jpeg.as_deref()) {
            let meta = PartialMetadata {
                log_time: Some(stamp_ns),
            };
            self.channels[m.channel as usize].log_with_meta(&m.data, meta);
        }
    }

    /// Stops the server (clients are disconnected).
    pub async fn stop(&self) {
        let handle = self.server.lock().ok().and_then(|mut h| h.take());
        if let Some(h) = handle {
            h.stop().wait().await;
        }
    }
}

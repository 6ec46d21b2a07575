//! The live view: a Foxglove WebSocket server (the official `foxglove` crate) that publishes,
//! while a recording runs, every message the episode file gets, on the same topics, with the
//! same schemas and the same bytes, stamped with the same log time. An operator opens it in the
//! Foxglove app (`ws://HOST:PORT`) and watches cameras, robot state, actions, detections and the
//! arm's pose (`/tf`, a `foxglove.FrameTransform`, for the 3D panel) as they are recorded.
//!
//! Channels live as long as the server, so one server serves every episode of a session. A
//! server that cannot start is an error before recording begins; once running, publishing never
//! blocks or fails the recording (a slow viewer loses messages, the file does not).

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

use foxglove::{PartialMetadata, RawChannel, Schema};

use crate::episode::schema::ChannelSpec;

/// The address `--live` listens on when none is given: this machine only.
pub const DEFAULT_LIVE_ADDR: &str = "127.0.0.1:8765";

/// A live view that could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The server did not start (the port is taken, say).
    #[error("the live view cannot listen on {addr}: {why}")]
    Start {
        /// The address.
        addr: SocketAddr,
        /// The library's message.
        why: String,
    },
}

/// A running live view.
pub struct LiveView {
    ctx: Arc<foxglove::Context>,
    addr: SocketAddr,
    channels: Mutex<HashMap<String, Arc<RawChannel>>>,
    _server: foxglove::WebSocketServerHandle,
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveView")
            .field("addr", &self.addr)
            .finish()
    }
}

impl LiveView {
    /// Starts a server on `addr` (port 0 picks a free one) with every channel an episode with
    /// `cameras` records, so a viewer that connects before the first episode sees them all at
    /// once. Call it outside any async runtime.
    pub fn start(addr: SocketAddr, cameras: &[&str]) -> Result<Arc<Self>, LiveError> {
        let ctx = foxglove::Context::new();
        let server = foxglove::WebSocketServer::new()
            .name("fowm recorder")
            .bind(addr.ip().to_string(), addr.port())
            .context(&ctx)
            .start_blocking()
            .map_err(|e| LiveError::Start {
                addr,
                why: e.to_string(),
            })?;
        let bound = SocketAddr::new(addr.ip(), server.port());
        let live = Arc::new(LiveView {
            ctx,
            addr: bound,
            channels: Mutex::new(HashMap::new()),
            _server: server,
        });
        for spec in crate::episode::schema::channels(cameras.iter().copied()) {
            live.channel(&spec);
        }
        Ok(live)
    }

    /// Where it listens.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The channel of `spec`, made on first use. Returns `None` if the library refuses it
    /// (logged); recording goes on without it.
    pub fn channel(&self, spec: &ChannelSpec) -> Option<Arc<RawChannel>> {
        let mut map = self.channels.lock().ok()?;
        let topic = spec.topic();
        if let Some(c) = map.get(&topic) {
            return Some(c.clone());
        }
        match self
            .ctx
            .channel_builder(topic.clone())
            .message_encoding(spec.encoding)
            .schema(Schema::new(
                spec.schema_name,
                spec.schema_encoding,
                spec.schema.clone(),
            ))
            .build_raw()
        {
            Ok(c) => {
                map.insert(topic, c.clone());
                Some(c)
            }
            Err(e) => {
                log::warn!("live view: no channel {topic}: {e}");
                None
            }
        }
    }
}

/// Publishes `data` on `channel` with `log_time` (ns since the Unix epoch).
pub fn publish(channel: &RawChannel, log_time: u64, data: &[u8]) {
    channel.log_with_meta(
        data,
        PartialMetadata {
            log_time: Some(log_time),
        },
    );
}

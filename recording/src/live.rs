//! The live view: a Foxglove WebSocket server (protocol `foxglove.sdk.v1`) with its own context
//! and one raw channel per topic, fed the bytes the MCAP log gets. A slow viewer never blocks
//! the writer: the server keeps a per-client queue and drops the oldest message when it is full.

use anyhow::{Context as _, Result};
use foxglove::{Context, Encode, RawChannel, WebSocketServerHandle};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;

/// Messages queued per client before the oldest is dropped: 8192 ride out ~10 s of a starved
/// sender at the daemon's ≈ 800 messages/s.
const BACKLOG: usize = 8192;

pub(crate) struct Live {
    /// The address asked for, with the port bound (port 0 asks for a free one).
    addr: SocketAddr,
    context: Arc<Context>,
    server: Option<WebSocketServerHandle>,
    channels: BTreeMap<&'static str, Arc<RawChannel>>,
}

impl Live {
    /// Listen on `addr` (port 0: a free port); `name` is what Foxglove shows for the server.
    pub(crate) fn start(addr: SocketAddr, name: &str) -> Result<Self> {
        let context = Context::new();
        let server = context
            .websocket_server()
            .name(name)
            .message_backlog_size(BACKLOG)
            .bind(addr.ip().to_string(), addr.port())
            .start_blocking()
            .with_context(|| format!("start the live Foxglove server on {addr}"))?;
        Ok(Self {
            addr: SocketAddr::new(addr.ip(), server.port()),
            context,
            server: Some(server),
            channels: BTreeMap::new(),
        })
    }

    /// `ws://ip:port` while the server runs.
    pub(crate) fn url(&self) -> Option<String> {
        self.server.as_ref().map(|_| format!("ws://{}", self.addr))
    }

    pub(crate) fn log<M: Encode>(&mut self, topic: &'static str, bytes: &[u8], log_time: u64) {
        let channel = match self.channels.get(topic) {
            Some(c) => c,
            None => {
                let built = self
                    .context
                    .channel_builder(topic)
                    .message_encoding(M::get_message_encoding())
                    .schema(M::get_schema())
                    .build_raw();
                let Ok(c) = built else {
                    return;
                };
                self.channels.entry(topic).or_insert(c)
            }
        };
        channel.log_with_meta(bytes, foxglove::PartialMetadata::with_log_time(log_time));
    }

    pub(crate) fn stop(&mut self) {
        if let Some(server) = self.server.take() {
            server.stop().wait_blocking();
        }
    }
}

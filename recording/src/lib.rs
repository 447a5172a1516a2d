//! trocar recordings: what the control daemon and the vision service write for Foxglove
//! (docs/observability.md). Every message is a typed value ([`foxglove::Encode`]: Foxglove's
//! standard schemas in protobuf, our own records as JSON with a schema derived by `schemars`),
//! encoded once and handed to every outlet of a [`Recording`]:
//!
//! | module | what |
//! |---|---|
//! | [`clock`] | one time base: the wall clock at start plus the monotonic time since |
//! | [`convert`] | nalgebra vectors, points, rotations and colours as Foxglove messages |
//! | `mcap_log` | the MCAP file in segments (zstd, metadata, attachments) |
//! | `live` | the Foxglove WebSocket server |
//! | [`records`] | JSON records that more than one program writes or reads |
//! | `client` | (feature `client`) a minimal `foxglove.sdk.v1` subscriber for tests and tools |
//! | `check` | (feature `client`) the offline check of an MCAP file with the Python `mcap` reader |
//!
//! Writer threads only: nothing here may run in a real-time loop (it allocates, writes files
//! and talks to sockets).

pub mod clock;
pub mod convert;
mod live;
mod mcap_log;
pub mod records;

#[cfg(feature = "client")]
pub mod check;
#[cfg(feature = "client")]
pub mod client;

pub use clock::RunClock;

use anyhow::{Context as _, Result};
use foxglove::Encode;
use std::collections::BTreeMap;
use std::fmt::Display;
use std::net::SocketAddr;
use std::path::Path;

/// Where a recording reports what went wrong; the owner decides how loudly.
pub trait ErrorSink {
    /// A write to `path` failed (the recording goes on: later writes are retried).
    fn failed(&mut self, path: &Path, error: &dyn Display);
    /// A message was dropped (not encodable, or no file open).
    fn dropped(&mut self);
}

/// What a program prints, before its ready line, when its live server is up: the words a user
/// follows, then the address. The pipeline and the tests read the address back with
/// [`live_url_in`].
pub const LIVE_VIEW: &str = "live view: open Foxglove → Open connection → ";

/// The line announcing the live server at `url`.
pub fn live_announcement(url: &str) -> String {
    format!("{LIVE_VIEW}{url}")
}

/// The address of a [`live_announcement`] line; `None` for any other line.
pub fn live_url_in(line: &str) -> Option<&str> {
    line.strip_prefix(LIVE_VIEW).map(str::trim)
}

/// What every MCAP segment carries besides the messages.
#[derive(Clone, Debug, Default)]
pub struct RecordingInfo {
    /// MCAP metadata record `trocar`: software version, controller, scenario, …
    pub metadata: BTreeMap<String, String>,
    /// MCAP attachments: (name, media type, bytes) — configs, the scenario, the URDF.
    pub attachments: Vec<(String, String, Vec<u8>)>,
}

/// Every outlet of one program's messages: an MCAP log and a live server, each optional.
pub struct Recording {
    mcap: Option<mcap_log::McapLog>,
    live: Option<live::Live>,
    /// Reused encode buffer.
    buffer: Vec<u8>,
}

impl Recording {
    /// An MCAP log at `mcap` (later segments beside it) and a live server on `live`, each if
    /// given; `program` names the writer in the MCAP header and the server. An error names the
    /// file or the address.
    pub fn create(mcap: Option<&Path>, live: Option<SocketAddr>, program: &str, info: RecordingInfo) -> Result<Self> {
        let library = format!("{program} {}", env!("CARGO_PKG_VERSION"));
        let mcap = mcap
            .map(|path| {
                mcap_log::McapLog::create(path, &library, info).with_context(|| format!("write {}", path.display()))
            })
            .transpose()?;
        let live = live.map(|a| live::Live::start(a, program)).transpose()?;
        Ok(Self {
            mcap,
            live,
            buffer: Vec::with_capacity(4096),
        })
    }

    /// No outlet (what a finished writer holds).
    pub fn none() -> Self {
        Self {
            mcap: None,
            live: None,
            buffer: Vec::new(),
        }
    }

    /// Whether any outlet is open.
    pub fn active(&self) -> bool {
        self.mcap.is_some() || self.live.is_some()
    }

    /// The live server's address to open in Foxglove (`ws://ip:port`, the port bound when
    /// port 0 was asked for).
    pub fn live_url(&self) -> Option<String> {
        self.live.as_ref().and_then(live::Live::url)
    }

    /// Whether the MCAP log is failing now (no open file).
    pub fn failing(&self) -> bool {
        self.mcap.as_ref().is_some_and(mcap_log::McapLog::failing)
    }

    /// Encode `message` once and hand it to every outlet, at `log_time` (ns since the epoch).
    pub fn publish<M: Encode>(&mut self, topic: &'static str, message: &M, log_time: u64, errors: &mut dyn ErrorSink) {
        if !self.active() {
            return;
        }
        self.buffer.clear();
        if message.encode(&mut self.buffer).is_err() {
            errors.dropped();
            return;
        }
        if let Some(m) = self.mcap.as_mut() {
            m.write::<M>(topic, &self.buffer, log_time, errors);
        }
        if let Some(l) = self.live.as_mut() {
            l.log::<M>(topic, &self.buffer, log_time);
        }
    }

    /// Finish the MCAP log's current chunk and fsync it.
    pub fn sync(&mut self, errors: &mut dyn ErrorSink) {
        if let Some(m) = self.mcap.as_mut() {
            m.sync(errors);
        }
    }

    /// Finish the MCAP log (summary, footer) and stop the live server; returns the MCAP
    /// segments written (0 without a log).
    pub fn finish(mut self, errors: &mut dyn ErrorSink) -> u32 {
        if let Some(l) = self.live.as_mut() {
            l.stop();
        }
        self.mcap.take().map_or(0, |m| m.finish(errors))
    }
}

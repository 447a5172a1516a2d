//! Where the writer's messages go: the run's MCAP log (`log.mcap`, zstd chunks, continued in
//! `log-<k>.mcap` after a write failure) and, with `run.live`, a Foxglove WebSocket server. Every
//! message is a typed value ([`foxglove::Encode`]: Foxglove's standard schemas in protobuf, our
//! own records as JSON with a schema derived by `schemars`), encoded once and handed to both.
//! Writer thread only: nothing here runs in the tick.
//!
//! One clock: a message's log time and its own timestamp are the run's start on the wall clock
//! plus the tick time of the record (`time_s`), so every channel is on one time base.

use super::writer::WriteErrors;
use anyhow::{Context as _, Result};
use foxglove::messages::Timestamp;
use foxglove::{Context, Encode, RawChannel, WebSocketServerHandle};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// First and longest wait before a failed MCAP file is replaced by the next segment.
const MCAP_RETRY_MIN: Duration = Duration::from_secs(1);
const MCAP_RETRY_MAX: Duration = Duration::from_secs(60);

/// What every MCAP segment carries besides the messages.
#[derive(Clone, Debug, Default)]
pub struct RecordingInfo {
    /// MCAP metadata record `trocar`: software version, controller, scenario, …
    pub metadata: BTreeMap<String, String>,
    /// MCAP attachments: (name, media type, bytes) — the config, the scenario, the URDF.
    pub attachments: Vec<(String, String, Vec<u8>)>,
}

/// The run's time base: wall-clock nanoseconds at tick time 0.
#[derive(Clone, Copy, Debug)]
pub struct RunClock {
    start_ns: u64,
}

impl RunClock {
    /// Tick time 0 is now.
    pub fn starting_now() -> Self {
        Self {
            start_ns: trocar_shared::clock::realtime_ns(),
        }
    }

    /// Nanoseconds since the Unix epoch of tick time `time_s`.
    pub fn ns(&self, time_s: f64) -> u64 {
        self.start_ns + (time_s.max(0.0) * 1e9) as u64
    }

    /// The same instant as a Foxglove timestamp.
    pub fn stamp(&self, time_s: f64) -> Timestamp {
        let ns = self.ns(time_s);
        Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
    }
}

/// One MCAP file; channels are registered on their first message.
struct McapFile {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    /// The same file, for fsync.
    file: File,
    channels: BTreeMap<&'static str, u16>,
    sequence: u32,
}

impl McapFile {
    fn create(path: &Path, info: &RecordingInfo) -> Result<Self> {
        let file = File::create(path).with_context(|| format!("create {}", path.display()))?;
        let sync = file.try_clone()?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(concat!("trocar-daemon ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))?;
        writer.write_metadata(&mcap::records::Metadata {
            name: "trocar".into(),
            metadata: info.metadata.clone(),
        })?;
        let now = trocar_shared::clock::realtime_ns();
        for (name, media_type, data) in &info.attachments {
            writer.attach(&mcap::Attachment {
                log_time: now,
                create_time: now,
                name: name.clone(),
                media_type: media_type.clone(),
                data: std::borrow::Cow::Borrowed(data),
            })?;
        }
        Ok(Self {
            path: path.to_path_buf(),
            writer,
            file: sync,
            channels: BTreeMap::new(),
            sequence: 0,
        })
    }

    fn channel<M: Encode>(&mut self, topic: &'static str) -> Result<u16> {
        if let Some(id) = self.channels.get(topic) {
            return Ok(*id);
        }
        let schema = M::get_schema().with_context(|| format!("{topic}: message type without a schema"))?;
        let schema_id = self.writer.add_schema(&schema.name, &schema.encoding, &schema.data)?;
        let id = self
            .writer
            .add_channel(schema_id, topic, &M::get_message_encoding(), &BTreeMap::new())?;
        self.channels.insert(topic, id);
        Ok(id)
    }

    fn write<M: Encode>(&mut self, topic: &'static str, bytes: &[u8], log_time: u64) -> Result<()> {
        let channel_id = self.channel::<M>(topic)?;
        self.sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time,
            publish_time: log_time,
        };
        self.writer.write_to_known_channel(&header, bytes)?;
        Ok(())
    }

    /// Finish the chunk (readers can stream to here) and fsync.
    fn sync(&mut self) -> Result<()> {
        self.writer.flush()?;
        self.file.sync_data()?;
        Ok(())
    }

    /// The summary and footer, then fsync.
    fn finish(mut self) -> Result<()> {
        self.writer.finish()?;
        self.writer.into_inner().flush()?;
        self.file.sync_data()?;
        Ok(())
    }
}

/// The run's MCAP log: `log.mcap`, continued in `log-<k>.mcap` after a write failure.
struct McapLog {
    dir: PathBuf,
    info: RecordingInfo,
    open: Option<McapFile>,
    /// Segment number of `open` (or of the last one).
    segment: u32,
    retry_at: Instant,
    backoff: Duration,
}

impl McapLog {
    fn path(dir: &Path, segment: u32) -> PathBuf {
        match segment {
            1 => dir.join("log.mcap"),
            k => dir.join(format!("log-{k}.mcap")),
        }
    }

    fn create(dir: &Path, info: RecordingInfo) -> Result<Self> {
        Ok(Self {
            open: Some(McapFile::create(&Self::path(dir, 1), &info)?),
            dir: dir.to_path_buf(),
            info,
            segment: 1,
            retry_at: Instant::now(),
            backoff: MCAP_RETRY_MIN,
        })
    }

    /// The open file, or a new segment if the retry is due; `None` drops the message.
    fn file(&mut self, errors: &mut WriteErrors) -> Option<&mut McapFile> {
        if self.open.is_none() && Instant::now() >= self.retry_at {
            let path = Self::path(&self.dir, self.segment + 1);
            match McapFile::create(&path, &self.info) {
                Ok(m) => {
                    let _ = writeln!(std::io::stderr(), "log: the MCAP log continues in {}", path.display());
                    self.segment += 1;
                    self.backoff = MCAP_RETRY_MIN;
                    self.open = Some(m);
                }
                Err(e) => {
                    errors.failed(&path, &format!("{e:#}"));
                    self.wait();
                }
            }
        }
        self.open.as_mut()
    }

    fn wait(&mut self) {
        self.retry_at = Instant::now() + self.backoff;
        self.backoff = (self.backoff * 2).min(MCAP_RETRY_MAX);
    }

    /// A write failed: leave the file as it stands (its finished chunks stay readable; no
    /// summary is written over a broken chunk) and try a new segment later.
    fn abandon(&mut self, errors: &mut WriteErrors, e: &anyhow::Error) {
        if let Some(m) = self.open.take() {
            errors.failed(&m.path, &format!("{e:#}"));
            drop(m.writer.into_inner());
        }
        self.wait();
    }

    fn write<M: Encode>(&mut self, topic: &'static str, bytes: &[u8], log_time: u64, errors: &mut WriteErrors) {
        let Some(m) = self.file(errors) else {
            errors.report.dropped_records += 1;
            return;
        };
        if let Err(e) = m.write::<M>(topic, bytes, log_time) {
            errors.report.dropped_records += 1;
            self.abandon(errors, &e);
        }
    }

    fn sync(&mut self, errors: &mut WriteErrors) {
        if let Some(m) = self.file(errors) {
            if let Err(e) = m.sync() {
                self.abandon(errors, &e);
            }
        }
    }

    fn finish(mut self, errors: &mut WriteErrors) -> u32 {
        if let Some(m) = self.open.take() {
            let path = m.path.clone();
            if let Err(e) = m.finish() {
                errors.failed(&path, &format!("{e:#}"));
            }
        }
        self.segment
    }
}

/// The live view: a Foxglove WebSocket server with its own context and one raw channel per
/// topic, fed the bytes the MCAP log gets.
struct Live {
    context: Arc<Context>,
    server: Option<WebSocketServerHandle>,
    channels: BTreeMap<&'static str, Arc<RawChannel>>,
}

impl Live {
    fn start(addr: SocketAddr, name: &str) -> Result<Self> {
        let context = Context::new();
        let server = context
            .websocket_server()
            .name(name)
            // Per-client queue, drop-oldest when full: 8192 messages ride out ~10 s of a starved
            // sender at the daemon's ≈ 800 messages/s without ever blocking the writer.
            .message_backlog_size(8192)
            .bind(addr.ip().to_string(), addr.port())
            .start_blocking()
            .with_context(|| format!("start the live Foxglove server on {addr}"))?;
        Ok(Self {
            context,
            server: Some(server),
            channels: BTreeMap::new(),
        })
    }

    fn port(&self) -> Option<u16> {
        self.server.as_ref().map(|s| s.port())
    }

    fn log<M: Encode>(&mut self, topic: &'static str, bytes: &[u8], log_time: u64) {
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

    fn stop(&mut self) {
        if let Some(server) = self.server.take() {
            server.stop().wait_blocking();
        }
    }
}

/// Every outlet of the writer's messages.
pub(crate) struct Recording {
    mcap: Option<McapLog>,
    live: Option<Live>,
    /// Reused encode buffer.
    buffer: Vec<u8>,
}

impl Recording {
    /// `log.mcap` in `dir` if `mcap`, and the live server on `live` if given. An error names
    /// the file or the address.
    pub(crate) fn create(dir: &Path, mcap: bool, live: Option<SocketAddr>, info: RecordingInfo) -> Result<Self> {
        let mcap = match mcap {
            true => {
                Some(McapLog::create(dir, info).with_context(|| format!("write {}", dir.join("log.mcap").display()))?)
            }
            false => None,
        };
        let live = live.map(|a| Live::start(a, "trocar-daemon")).transpose()?;
        Ok(Self {
            mcap,
            live,
            buffer: Vec::with_capacity(4096),
        })
    }

    /// No outlet (what a finished writer holds).
    pub(crate) fn none() -> Self {
        Self {
            mcap: None,
            live: None,
            buffer: Vec::new(),
        }
    }

    /// The live server's port (the one bound, when port 0 was asked for).
    pub(crate) fn live_port(&self) -> Option<u16> {
        self.live.as_ref().and_then(Live::port)
    }

    /// Whether the MCAP log is failing now (no open file).
    pub(crate) fn failing(&self) -> bool {
        self.mcap.as_ref().is_some_and(|m| m.open.is_none())
    }

    /// Encode `message` once and hand it to every outlet, at `log_time` (ns since the epoch).
    pub(crate) fn publish<M: Encode>(
        &mut self,
        topic: &'static str,
        message: &M,
        log_time: u64,
        errors: &mut WriteErrors,
    ) {
        if self.mcap.is_none() && self.live.is_none() {
            return;
        }
        self.buffer.clear();
        if message.encode(&mut self.buffer).is_err() {
            errors.report.dropped_records += 1;
            return;
        }
        if let Some(m) = self.mcap.as_mut() {
            m.write::<M>(topic, &self.buffer, log_time, errors);
        }
        if let Some(l) = self.live.as_mut() {
            l.log::<M>(topic, &self.buffer, log_time);
        }
    }

    /// The periodic chunk finish + fsync of the MCAP log.
    pub(crate) fn sync(&mut self, errors: &mut WriteErrors) {
        if let Some(m) = self.mcap.as_mut() {
            m.sync(errors);
        }
    }

    /// Finish the MCAP log (summary, footer) and stop the live server; returns the MCAP
    /// segments written (0 without a log).
    pub(crate) fn finish(mut self, errors: &mut WriteErrors) -> u32 {
        if let Some(l) = self.live.as_mut() {
            l.stop();
        }
        self.mcap.take().map_or(0, |m| m.finish(errors))
    }
}

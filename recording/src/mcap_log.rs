//! The recording's MCAP log: zstd chunks, finished and fsynced on [`McapLog::sync`], MCAP
//! metadata and attachments at the start of every file, and after a write failure a new
//! segment (`log.mcap` → `log-2.mcap`, `log-3.mcap`, …) opened after 1 s, doubling up to 60 s
//! while opening fails. A failed file is left as it stands: its finished chunks stay readable
//! (no summary is written over a broken chunk).

use crate::{ErrorSink, RecordingInfo};
use anyhow::{Context as _, Result};
use foxglove::Encode;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// First and longest wait before a failed MCAP file is replaced by the next segment.
const RETRY_MIN: Duration = Duration::from_secs(1);
const RETRY_MAX: Duration = Duration::from_secs(60);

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
    fn create(path: &Path, library: &str, info: &RecordingInfo) -> Result<Self> {
        let file = File::create(path).with_context(|| format!("create {}", path.display()))?;
        let sync = file.try_clone()?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(library)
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

/// An MCAP log in segments: the first at the path asked for, the next ones beside it.
pub(crate) struct McapLog {
    first: PathBuf,
    library: String,
    info: RecordingInfo,
    open: Option<McapFile>,
    /// Segment number of `open` (or of the last one).
    segment: u32,
    retry_at: Instant,
    backoff: Duration,
}

impl McapLog {
    /// Segment `k` of the log whose first file is `first`: `log.mcap`, `log-2.mcap`, …
    pub(crate) fn segment_path(first: &Path, k: u32) -> PathBuf {
        if k <= 1 {
            return first.to_path_buf();
        }
        let stem = first.file_stem().map_or("log".into(), |s| s.to_string_lossy());
        let name = match first.extension() {
            Some(ext) => format!("{stem}-{k}.{}", ext.to_string_lossy()),
            None => format!("{stem}-{k}"),
        };
        first.with_file_name(name)
    }

    pub(crate) fn create(first: &Path, library: &str, info: RecordingInfo) -> Result<Self> {
        Ok(Self {
            open: Some(McapFile::create(first, library, &info)?),
            first: first.to_path_buf(),
            library: library.to_string(),
            info,
            segment: 1,
            retry_at: Instant::now(),
            backoff: RETRY_MIN,
        })
    }

    /// Whether the log is failing now (no open file).
    pub(crate) fn failing(&self) -> bool {
        self.open.is_none()
    }

    /// The open file, or a new segment if the retry is due; `None` drops the message.
    fn file(&mut self, errors: &mut dyn ErrorSink) -> Option<&mut McapFile> {
        if self.open.is_none() && Instant::now() >= self.retry_at {
            let path = Self::segment_path(&self.first, self.segment + 1);
            match McapFile::create(&path, &self.library, &self.info) {
                Ok(m) => {
                    let _ = writeln!(std::io::stderr(), "log: the MCAP log continues in {}", path.display());
                    self.segment += 1;
                    self.backoff = RETRY_MIN;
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
        self.backoff = (self.backoff * 2).min(RETRY_MAX);
    }

    /// A write failed: leave the file as it stands and try a new segment later.
    fn abandon(&mut self, errors: &mut dyn ErrorSink, e: &anyhow::Error) {
        if let Some(m) = self.open.take() {
            errors.failed(&m.path, &format!("{e:#}"));
            drop(m.writer.into_inner());
        }
        self.wait();
    }

    pub(crate) fn write<M: Encode>(
        &mut self,
        topic: &'static str,
        bytes: &[u8],
        log_time: u64,
        errors: &mut dyn ErrorSink,
    ) {
        let Some(m) = self.file(errors) else {
            errors.dropped();
            return;
        };
        if let Err(e) = m.write::<M>(topic, bytes, log_time) {
            errors.dropped();
            self.abandon(errors, &e);
        }
    }

    pub(crate) fn sync(&mut self, errors: &mut dyn ErrorSink) {
        if let Some(m) = self.file(errors) {
            if let Err(e) = m.sync() {
                self.abandon(errors, &e);
            }
        }
    }

    /// Finish the open file; returns the number of segments written.
    pub(crate) fn finish(mut self, errors: &mut dyn ErrorSink) -> u32 {
        if let Some(m) = self.open.take() {
            let path = m.path.clone();
            if let Err(e) = m.finish() {
                errors.failed(&path, &format!("{e:#}"));
            }
        }
        self.segment
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn later_segments_are_named_beside_the_first() {
        let p = Path::new("/run/7/log.mcap");
        assert_eq!(McapLog::segment_path(p, 1), p);
        assert_eq!(McapLog::segment_path(p, 3), Path::new("/run/7/log-3.mcap"));
        assert_eq!(
            McapLog::segment_path(Path::new("v/vision.mcap"), 2),
            Path::new("v/vision-2.mcap")
        );
    }
}

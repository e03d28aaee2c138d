//! An `.rrd` file that is complete after every flush, so a run killed between two stages
//! leaves a recording that `rerun rrd verify` accepts.
//!
//! Rerun's own `FileSink` writes the end-of-stream marker and the footer (the RRD manifest,
//! an index of every chunk) only when the stream closes: a process killed before then leaves a
//! file that loads but fails `rerun rrd verify` with "Missing RRD footer". Concatenating
//! finished files does not help either (a reader then finds several manifests). So this sink
//! writes the stream itself and, at every flush, writes the messages logged since the last
//! flush where the previous footer began, followed by a new footer indexing every chunk so
//! far. Between flushes the new messages wait in memory (encoded), so the file on disk is
//! always the last flush's complete stream; only a kill during the write of a flush itself can
//! leave it without a footer (the stage cache keeps every stage's own part, and a resumed run
//! writes the recording again).
//!
//! The footer is built with Rerun's `RrdManifestBuilder`, which is consumed by building and
//! cannot be cloned, so it is rebuilt at every flush from a small copy of each chunk kept here:
//! the chunk's record batch with every list column emptied of its values but keeping its
//! length and nulls, which is all the manifest reads (ids, entity paths, row counts, time
//! ranges per component, the schema). A chunk's copy costs a few bytes per row.

use re_chunk::external::arrow::array::{Array, ArrayRef, ListArray, new_empty_array};
use re_chunk::external::arrow::buffer::OffsetBuffer;
use re_chunk::external::arrow::datatypes::DataType;
use re_chunk::external::arrow::error::ArrowError;
use re_chunk::external::arrow::record_batch::{RecordBatch, RecordBatchOptions};
use re_log_encoding::{
    CrateVersion, Encodable as _, EncodingOptions, MessageHeader, MessageKind, RRD_FOURCC, RrdFooter,
    RrdManifestBuilder, StreamFooter, StreamHeader, ToTransport as _,
};
use re_log_types::{LogMsg, StoreId};
use std::collections::HashMap;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};

/// What the manifest needs of one chunk (see the module's notes).
struct Indexed {
    skeleton: re_sorbet::ChunkBatch,
    span: re_span::Span<u64>,
    uncompressed: u64,
}

struct State {
    path: PathBuf,
    file: std::fs::File,
    options: EncodingOptions,
    /// The encoded messages (each with its message header) logged since the last flush.
    pending: Vec<u8>,
    /// Bytes of the stream header and the messages already in the file (where its footer
    /// starts, and where `pending` goes).
    in_file: u64,
    /// Every chunk so far, per store (the recording and its blueprint).
    chunks: Vec<(StoreId, Vec<Indexed>)>,
    /// The first failure: reported by the next flush, and nothing more is written.
    error: Option<String>,
    /// Whether the file holds every message sent (nothing pending).
    complete: bool,
    /// Pending bytes beyond which the next message writes the file out without waiting for a
    /// flush, so memory stays bounded whatever a stage logs.
    max_pending: usize,
}

/// [`State::max_pending`] of a recording: a stage that logs more (a long sequence's images)
/// writes out, footer and all, every 64 MiB.
const MAX_PENDING: usize = 64 << 20;

fn text(e: impl std::fmt::Display) -> String {
    e.to_string()
}

impl State {
    fn append(&mut self, msg: &LogMsg) -> Result<(), String> {
        // As Rerun's encoder writes a message: its transport form, with a message header.
        let transport = msg.to_transport(self.options.compression).map_err(text)?;
        let start = self.in_file + self.pending.len() as u64;
        let n = transport.to_rrd_bytes(&mut self.pending).map_err(text)?;
        let header = MessageHeader::ENCODED_SIZE_BYTES as u64;
        if let LogMsg::ArrowMsg(store, arrow) = msg {
            let skeleton = re_sorbet::ChunkBatch::try_from(&skeleton(&arrow.batch).map_err(text)?).map_err(text)?;
            let span = re_span::Span::from_start_len(start + header, n - header);
            let entry = Indexed { skeleton, span, uncompressed: transport.byte_size_uncompressed() };
            match self.chunks.iter_mut().find(|(s, _)| s == store) {
                Some((_, v)) => v.push(entry),
                None => self.chunks.push((store.clone(), vec![entry])),
            }
        }
        self.complete = false;
        Ok(())
    }

    /// Write the pending messages and a footer over every chunk so far.
    fn write_out(&mut self) -> Result<(), String> {
        if self.complete {
            return Ok(());
        }
        let mut manifests = HashMap::new();
        for (store, chunks) in &self.chunks {
            let mut b = RrdManifestBuilder::default();
            for c in chunks {
                b.append(&c.skeleton, c.span, c.uncompressed).map_err(text)?;
            }
            manifests.insert(store.clone(), b.build(store.clone()).map_err(text)?);
        }
        let footer = RrdFooter { manifests }.to_transport(()).map_err(text)?;
        let mut footer_bytes = Vec::new();
        footer.to_rrd_bytes(&mut footer_bytes).map_err(text)?;

        let messages = self.pending.len() as u64;
        let mut out = std::mem::take(&mut self.pending);
        // As Rerun's encoder ends a stream: an end-of-stream message carrying the footer, then
        // the stream footer that points at it.
        MessageHeader { kind: MessageKind::End, len: footer_bytes.len() as u64 }
            .to_rrd_bytes(&mut out)
            .map_err(text)?;
        let footer_at = self.in_file + out.len() as u64;
        out.extend_from_slice(&footer_bytes);
        StreamFooter::from_rrd_footer_bytes(footer_at, &footer_bytes).to_rrd_bytes(&mut out).map_err(text)?;

        // Over the old footer, which began where the new messages begin; the file never gets
        // shorter (a footer only grows), but is cut to length in case.
        self.file.seek(SeekFrom::Start(self.in_file)).map_err(text)?;
        self.file.write_all(&out).map_err(text)?;
        self.file.set_len(self.in_file + out.len() as u64).map_err(text)?;
        self.file.flush().map_err(text)?;
        self.in_file += messages;
        self.complete = true;
        Ok(())
    }

    fn flush(&mut self) -> Result<(), String> {
        if let Some(e) = &self.error {
            return Err(e.clone());
        }
        let r = self.write_out();
        if let Err(e) = &r {
            self.error = Some(e.clone());
        }
        r
    }
}

/// The record batch of a chunk with every list column's values dropped (each row an empty list
/// or null, as it was): the same schema, row count, ids, times and nulls.
fn skeleton(batch: &RecordBatch) -> Result<RecordBatch, ArrowError> {
    let columns: Vec<ArrayRef> = batch
        .columns()
        .iter()
        .map(|c| match (c.data_type(), c.as_any().downcast_ref::<ListArray>()) {
            (DataType::List(field), Some(list)) => Ok::<ArrayRef, ArrowError>(Arc::new(ListArray::try_new(
                field.clone(),
                OffsetBuffer::new_zeroed(list.len()),
                new_empty_array(field.data_type()),
                list.nulls().cloned(),
            )?) as ArrayRef),
            _ => Ok(c.clone()),
        })
        .collect::<Result<_, _>>()?;
    RecordBatch::try_new_with_options(
        batch.schema(),
        columns,
        &RecordBatchOptions::new().with_row_count(Some(batch.num_rows())),
    )
}

/// A Rerun log sink writing `path` as an `.rrd` file that is complete after every flush.
pub struct CheckpointedFileSink(Mutex<State>);

impl CheckpointedFileSink {
    /// Create (or truncate) `path`; it holds a complete, empty stream at once.
    pub fn create(path: &Path) -> Result<Self, String> {
        Self::with_max_pending(path, MAX_PENDING)
    }

    /// [`Self::create`] with another bound on the bytes kept in memory between flushes.
    fn with_max_pending(path: &Path, max_pending: usize) -> Result<Self, String> {
        let file = std::fs::File::create(path).map_err(text)?;
        let options = EncodingOptions::PROTOBUF_COMPRESSED;
        let mut pending = Vec::new();
        StreamHeader { fourcc: RRD_FOURCC, version: CrateVersion::LOCAL.to_bytes(), options }
            .to_rrd_bytes(&mut pending)
            .map_err(text)?;
        let mut state = State {
            path: path.to_path_buf(),
            file,
            options,
            pending,
            in_file: 0,
            chunks: Vec::new(),
            error: None,
            complete: false,
            max_pending,
        };
        state.flush()?;
        Ok(Self(Mutex::new(state)))
    }

    fn state(&self) -> MutexGuard<'_, State> {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

impl rerun::sink::LogSink for CheckpointedFileSink {
    fn send(&self, msg: LogMsg) {
        let mut s = self.state();
        if s.error.is_none()
            && let Err(e) = s.append(&msg)
        {
            s.error = Some(e);
        }
        if s.pending.len() > s.max_pending {
            // A failure is kept in `error` and reported by the next flush.
            let _ = s.flush();
        }
    }

    fn flush_blocking(&self, _timeout: std::time::Duration) -> Result<(), rerun::sink::SinkFlushError> {
        let mut s = self.state();
        let path = s.path.display().to_string();
        s.flush().map_err(|e| rerun::sink::SinkFlushError::failed(format!("writing {path}: {e}")))
    }
}

impl Drop for CheckpointedFileSink {
    fn drop(&mut self) {
        // What was sent since the last flush (normally nothing: `Recorder::finish` flushes).
        let _ = self.state().flush();
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;
    use rerun::sink::LogSink as _;

    /// The messages of an `.rrd` file, decoded; an error if it does not end with a footer.
    fn decoded(path: &Path) -> usize {
        assert!(crate::inspect::has_footer(path).unwrap(), "{}: no footer", path.display());
        let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
        re_log_encoding::DecoderApp::decode_eager(file).unwrap().map(|m| m.unwrap()).count()
    }

    #[test]
    fn more_than_the_bound_pending_is_written_out_complete_without_a_flush() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("bounded.rrd");
        let (rec, storage) = crate::Recorder::memory("bounded", 100_000).unwrap();
        let cloud = countertop_core::PointCloud::from_positions((0..2000).map(|i| [i as f32, 0.0, 0.0]).collect());
        rec.cloud("world/a", &cloud, 0.01).unwrap();
        rec.cloud("world/b", &cloud, 0.01).unwrap();
        rec.flush().unwrap();
        let messages = storage.take();
        assert!(messages.len() >= 3, "{}", messages.len());
        // A bound smaller than one message: each one is written out as it comes.
        let sink = CheckpointedFileSink::with_max_pending(&path, 16).unwrap();
        for (k, m) in messages.iter().enumerate() {
            sink.send(m.clone());
            assert_eq!(decoded(&path), k + 1, "after message {k}");
        }
        // With the default bound, nothing reaches the file before a flush.
        let path2 = tmp.path().join("default.rrd");
        let sink2 = CheckpointedFileSink::create(&path2).unwrap();
        for m in &messages {
            sink2.send(m.clone());
        }
        let before = std::fs::metadata(&path2).unwrap().len();
        sink2.flush_blocking(std::time::Duration::MAX).unwrap();
        assert!(std::fs::metadata(&path2).unwrap().len() > before);
        assert_eq!(decoded(&path2), messages.len());
        drop((sink, sink2));
    }
}

//! Reading ROS 2 bags: topics, typed message streams, attachments and metadata.

use std::collections::BTreeMap;
use std::fs;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use mcap::records::Record;
use orchard_core::Stamp;

use super::summary::{totals, BagSummary, TopicSummary};
use super::MESSAGE_ENCODING;
use crate::ros::RosMessage;
use crate::IoError;

/// A channel of the file: one topic with one type and encoding.
#[derive(Debug, Clone)]
struct ChannelInfo {
    topic: String,
    type_name: String,
    encoding: String,
}

/// A chunk of the file: where its record body lies and which channels have messages in it.
#[derive(Debug, Clone)]
struct ChunkInfo {
    /// Byte range of the chunk record's body in the file.
    body: Range<usize>,
    /// Channels with messages in the chunk, from its message indexes (sorted, deduplicated);
    /// `None` when the chunk has no message index, so any channel may be in it.
    channels: Option<Vec<u16>>,
}

/// Message payloads of one channel held after one pass over the file
/// ([`BagReader::preload`]): `(log time, range in bytes)` in file order.
#[derive(Debug, Default)]
struct Preloaded {
    bytes: Vec<u8>,
    /// `(position in the pass, log time, payload range in bytes)`.
    entries: Vec<(usize, u64, Range<usize>)>,
}

/// Reads a ROS 2 bag (single MCAP file) held in memory.
///
/// [`open`](Self::open) reads the whole file and indexes it from its records' framing, its
/// message-index records and its summary section, decompressing only chunks that lack a message
/// index (or when channel records are found only inside chunks). Each call to
/// [`messages`](Self::messages) decompresses the chunks that hold the topic, once;
/// [`preload`](Self::preload) reads several topics in one pass.
#[derive(Debug)]
pub struct BagReader {
    path: PathBuf,
    data: Vec<u8>,
    channels: BTreeMap<u16, ChannelInfo>,
    topics: Vec<TopicSummary>,
    attachments: Vec<(String, Vec<u8>)>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Chunks in file order.
    chunks: Vec<ChunkInfo>,
    /// Byte ranges of the bodies of message records outside chunks, in file order.
    loose_messages: Vec<Range<usize>>,
    /// Payloads read ahead by [`BagReader::preload`], by channel; taken by `messages`.
    preloaded: Mutex<BTreeMap<u16, Preloaded>>,
}

/// Length of a record's framing: opcode (1 byte) and body length (8 bytes).
const RECORD_FRAMING: usize = 9;

/// The records of `buf[range]` as `(opcode, body range in buf)`, checking that each record's
/// length stays within the range. `where_` names the region in errors.
fn records_in(
    buf: &[u8],
    range: Range<usize>,
    path: &Path,
    where_: &str,
) -> Result<Vec<(u8, Range<usize>)>, IoError> {
    let mut out = Vec::new();
    let mut pos = range.start;
    while pos < range.end {
        let bad = |what: String| IoError::Invalid {
            path: path.to_path_buf(),
            what: format!("{where_}: {what}"),
        };
        if range.end - pos < RECORD_FRAMING {
            return Err(bad(format!(
                "record at byte {pos} is cut short ({} bytes left, a record takes at least {RECORD_FRAMING})",
                range.end - pos
            )));
        }
        let op = buf[pos];
        let mut len_bytes = [0u8; 8];
        len_bytes.copy_from_slice(&buf[pos + 1..pos + RECORD_FRAMING]);
        let len = u64::from_le_bytes(len_bytes);
        let body_start = pos + RECORD_FRAMING;
        let left = (range.end - body_start) as u64;
        if len > left {
            return Err(bad(format!(
                "record at byte {pos} (opcode 0x{op:02x}) claims {len} bytes, {left} are left"
            )));
        }
        let body_end = body_start + len as usize;
        out.push((op, body_start..body_end));
        pos = body_end;
    }
    Ok(out)
}

/// Largest decompressed chunk accepted (bytes): far above any real chunk (rosbag2 writes
/// chunks of a few MiB), well below what a corrupt length would make us allocate.
const MAX_CHUNK_BYTES: u64 = 1 << 32;

/// The records of a chunk, decompressed into `out` (cleared first).
fn decompress_chunk(
    header: &mcap::records::ChunkHeader,
    data: &[u8],
    out: &mut Vec<u8>,
    path: &Path,
    at: usize,
) -> Result<(), IoError> {
    let bad = |what: String| IoError::Invalid {
        path: path.to_path_buf(),
        what: format!("chunk at byte {at}: {what}"),
    };
    if header.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(bad(format!(
            "uncompressed size {} exceeds the {MAX_CHUNK_BYTES}-byte limit",
            header.uncompressed_size
        )));
    }
    let size = header.uncompressed_size as usize;
    out.clear();
    match header.compression.as_str() {
        "" => out.extend_from_slice(data),
        "zstd" => {
            out.reserve(size);
            zstd::bulk::Decompressor::new()
                .and_then(|mut d| d.decompress_to_buffer(data, out))
                .map_err(|e| bad(format!("zstd: {e}")))?;
        }
        "lz4" => {
            use std::io::Read;
            out.reserve(size);
            lz4::Decoder::new(data)
                .and_then(|mut d| d.read_to_end(out))
                .map_err(|e| bad(format!("lz4: {e}")))?;
        }
        other => return Err(bad(format!("unsupported compression {other:?}"))),
    }
    if out.len() != size {
        return Err(bad(format!(
            "decompressed to {} bytes, its header says {size}",
            out.len()
        )));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(out) != header.uncompressed_crc {
        return Err(bad("CRC of the decompressed records does not match".into()));
    }
    Ok(())
}

impl BagReader {
    /// Opens and indexes a bag.
    pub fn open(path: &Path) -> Result<Self, IoError> {
        let data = fs::read(path).map_err(|source| IoError::Io {
            path: path.to_path_buf(),
            op: "read",
            source,
        })?;
        let mcap_err = |what: String| {
            let path = path.to_path_buf();
            move |source| IoError::Mcap { path, what, source }
        };
        let magic = mcap::MAGIC.len();
        if data.len() < 2 * magic || !data.starts_with(mcap::MAGIC) {
            return Err(IoError::Mcap {
                path: path.to_path_buf(),
                what: "file header".into(),
                source: mcap::McapError::BadMagic,
            });
        }
        if !data.ends_with(mcap::MAGIC) {
            return Err(IoError::Invalid {
                path: path.to_path_buf(),
                what: "no MCAP magic at the end of the file: the bag is truncated (was the \
                       recording stopped before it was closed?)"
                    .into(),
            });
        }

        let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
        let mut channel_records: BTreeMap<u16, mcap::records::Channel> = BTreeMap::new();
        let mut counts: BTreeMap<u16, TopicSummary> = BTreeMap::new();
        let mut attachments = Vec::new();
        let mut metadata = Vec::new();
        let mut chunks: Vec<ChunkInfo> = Vec::new();
        let mut loose_messages = Vec::new();
        // Message indexes follow their chunk; they belong to the last chunk seen.
        let mut indexed: Vec<bool> = Vec::new();
        let top = records_in(&data, magic..data.len() - magic, path, "file")?;
        let mut data_end = false;
        for (op, body) in top {
            if data_end && op == mcap::records::op::MESSAGE_INDEX {
                continue;
            }
            let record = mcap::read::parse_record(op, &data[body.clone()]).map_err(mcap_err(
                format!("record at byte {}", body.start - RECORD_FRAMING),
            ))?;
            match record {
                Record::Schema { header, .. } => {
                    schemas.entry(header.id).or_insert(header.name);
                }
                Record::Channel(c) => {
                    channel_records.entry(c.id).or_insert(c);
                }
                Record::Message { header, .. } => {
                    counts
                        .entry(header.channel_id)
                        .or_insert_with(|| TopicSummary::new("", ""))
                        .record(Stamp(header.log_time));
                    loose_messages.push(body);
                }
                Record::Chunk { .. } => {
                    chunks.push(ChunkInfo {
                        body,
                        channels: Some(Vec::new()),
                    });
                    indexed.push(false);
                }
                Record::MessageIndex(index) => {
                    let (Some(chunk), Some(has)) = (chunks.last_mut(), indexed.last_mut()) else {
                        continue;
                    };
                    *has = true;
                    if let Some(list) = chunk.channels.as_mut() {
                        list.push(index.channel_id);
                    }
                    let c = counts
                        .entry(index.channel_id)
                        .or_insert_with(|| TopicSummary::new("", ""));
                    for e in &index.records {
                        c.record(Stamp(e.log_time));
                    }
                }
                Record::Attachment { header, data, .. } => {
                    attachments.push((header.name, data.into_owned()))
                }
                Record::Metadata(m) => metadata.push((m.name, m.metadata)),
                Record::DataEnd(_) => data_end = true,
                _ => {}
            }
        }
        for (chunk, has) in chunks.iter_mut().zip(&indexed) {
            if !has {
                chunk.channels = None;
            }
        }
        // Chunks without a message index, or all of them when some channel is defined only
        // inside chunks (a file without a summary section), are read for their records.
        let missing_channel = counts.keys().any(|id| !channel_records.contains_key(id));
        let mut buf = Vec::new();
        for chunk in &chunks {
            let counted = chunk.channels.is_some();
            if counted && !missing_channel {
                continue;
            }
            let at = chunk.body.start - RECORD_FRAMING;
            let Record::Chunk {
                header,
                data: packed,
            } = mcap::read::parse_record(mcap::records::op::CHUNK, &data[chunk.body.clone()])
                .map_err(mcap_err(format!("chunk at byte {at}")))?
            else {
                unreachable!("parse_record with the chunk opcode gives a chunk");
            };
            decompress_chunk(&header, &packed, &mut buf, path, at)?;
            let inner = records_in(&buf, 0..buf.len(), path, &format!("chunk at byte {at}"))?;
            for (op, body) in inner {
                let record = mcap::read::parse_record(op, &buf[body])
                    .map_err(mcap_err(format!("record in the chunk at byte {at}")))?;
                match record {
                    Record::Schema { header, .. } => {
                        schemas.entry(header.id).or_insert(header.name);
                    }
                    Record::Channel(c) => {
                        channel_records.entry(c.id).or_insert(c);
                    }
                    Record::Message { header, .. } if !counted => {
                        counts
                            .entry(header.channel_id)
                            .or_insert_with(|| TopicSummary::new("", ""))
                            .record(Stamp(header.log_time));
                    }
                    _ => {}
                }
            }
        }
        let mut channels = BTreeMap::new();
        for (id, c) in channel_records {
            let type_name = schemas.get(&c.schema_id).cloned().unwrap_or_default();
            channels.insert(
                id,
                ChannelInfo {
                    topic: c.topic,
                    type_name,
                    encoding: c.message_encoding,
                },
            );
        }
        if let Some(&id) = counts.keys().find(|id| !channels.contains_key(id)) {
            return Err(IoError::Invalid {
                path: path.to_path_buf(),
                what: format!("message on channel {id}, which has no channel record"),
            });
        }

        // One entry per topic, in order of its first channel; channels sharing a topic merge.
        let mut topics: Vec<TopicSummary> = Vec::new();
        for (id, info) in &channels {
            let idx = match topics.iter().position(|t| t.topic == info.topic) {
                Some(i) => i,
                None => {
                    topics.push(TopicSummary::new(&info.topic, &info.type_name));
                    topics.len() - 1
                }
            };
            if let Some(c) = counts.get(id).filter(|c| c.count > 0) {
                let t = &mut topics[idx];
                if t.count == 0 {
                    t.first = c.first;
                    t.last = c.last;
                } else {
                    t.first = t.first.min(c.first);
                    t.last = t.last.max(c.last);
                }
                t.count += c.count;
            }
        }

        Ok(BagReader {
            path: path.to_path_buf(),
            data,
            channels,
            topics,
            attachments,
            metadata,
            chunks,
            loose_messages,
            preloaded: Mutex::new(BTreeMap::new()),
        })
    }

    /// The bag's file path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Message counts and time spans.
    pub fn summary(&self) -> Result<BagSummary, IoError> {
        let (messages, start, end) = totals(&self.topics);
        Ok(BagSummary {
            path: self.path.clone(),
            messages,
            topics: self.topics.clone(),
            start,
            end,
            bytes: self.data.len() as u64,
        })
    }

    /// Topics in the order of their channels.
    pub fn topics(&self) -> Vec<TopicSummary> {
        self.topics.clone()
    }

    /// Message encoding of `topic` (`cdr` for ROS 2 bags), if the bag has the topic.
    pub fn encoding(&self, topic: &str) -> Option<&str> {
        self.channels
            .values()
            .find(|c| c.topic == topic)
            .map(|c| c.encoding.as_str())
    }

    /// The channels of `topic`, checked to carry `M` in CDR: an error names the topic and
    /// what it carries instead, or the topics there are when it is missing.
    fn channels_of<M: RosMessage>(&self, topic: &str) -> Result<Vec<u16>, IoError> {
        let ids: Vec<u16> = self
            .channels
            .iter()
            .filter(|(_, c)| c.topic == topic)
            .map(|(&id, _)| id)
            .collect();
        if ids.is_empty() {
            return Err(IoError::TopicNotFound {
                path: self.path.clone(),
                topic: topic.to_string(),
                available: self
                    .topics
                    .iter()
                    .map(|t| t.topic.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
        for id in &ids {
            let c = &self.channels[id];
            if c.type_name != M::TYPE_NAME {
                return Err(IoError::TypeMismatch {
                    path: self.path.clone(),
                    topic: topic.to_string(),
                    expected: M::TYPE_NAME.to_string(),
                    actual: if c.type_name.is_empty() {
                        "(no schema)".into()
                    } else {
                        c.type_name.clone()
                    },
                });
            }
            if c.encoding != MESSAGE_ENCODING {
                return Err(IoError::Encoding {
                    path: self.path.clone(),
                    topic: topic.to_string(),
                    encoding: c.encoding.clone(),
                });
            }
        }
        Ok(ids)
    }

    /// All messages of `topic` decoded as `M`, sorted by log time (ties keep file order).
    ///
    /// Errors if the topic is missing, carries another type or encoding, or a message does not
    /// decode.
    pub fn messages<M: RosMessage>(&self, topic: &str) -> Result<Vec<(Stamp, M)>, IoError> {
        let ids = self.channels_of::<M>(topic)?;
        let mut out = Vec::new();
        let mut decode = |log_time: u64, data: &[u8]| -> Result<(), IoError> {
            let msg = crate::cdr::decode::<M>(data).map_err(|source| IoError::Decode {
                path: self.path.clone(),
                topic: topic.to_string(),
                type_name: M::TYPE_NAME.to_string(),
                index: out.len() as u64,
                log_time,
                source,
            })?;
            out.push((Stamp(log_time), msg));
            Ok(())
        };
        let taken: Option<Vec<Preloaded>> = {
            let mut pre = self.preloaded.lock().unwrap_or_else(|e| e.into_inner());
            ids.iter()
                .all(|id| pre.contains_key(id))
                .then(|| ids.iter().filter_map(|id| pre.remove(id)).collect())
        };
        match taken {
            Some(pre) => {
                let mut entries: Vec<(usize, u64, &[u8])> = pre
                    .iter()
                    .flat_map(|p| {
                        p.entries
                            .iter()
                            .map(|(seq, t, r)| (*seq, *t, &p.bytes[r.clone()]))
                    })
                    .collect();
                entries.sort_by_key(|e| e.0);
                for (_, log_time, data) in entries {
                    decode(log_time, data)?;
                }
            }
            None => self.for_each_message(&ids, |_, log_time, data| decode(log_time, data))?,
        }
        out.sort_by_key(|(t, _)| *t);
        Ok(out)
    }

    /// Calls `f(k, log time, message)` for every message on `topics[k]`, decoded as `M`, in
    /// file order, holding one message at a time (for streams too large to load at once, such
    /// as images). Errors as [`messages`](Self::messages) does; the first error `f` returns
    /// stops the pass and is returned.
    pub fn for_each<M: RosMessage, E: From<IoError>>(
        &self,
        topics: &[&str],
        mut f: impl FnMut(usize, Stamp, M) -> Result<(), E>,
    ) -> Result<(), E> {
        // Channel id → index into `topics`.
        let mut ids = Vec::new();
        for (k, topic) in topics.iter().enumerate() {
            ids.extend(self.channels_of::<M>(topic)?.into_iter().map(|id| (id, k)));
        }
        let channel_ids: Vec<u16> = ids.iter().map(|(id, _)| *id).collect();
        let mut counts = vec![0u64; topics.len()];
        let mut stopped: Option<E> = None;
        let pass = self.for_each_message(&channel_ids, |id, log_time, data| {
            let k = ids.iter().find(|(i, _)| *i == id).map_or(0, |(_, k)| *k);
            let msg = crate::cdr::decode::<M>(data).map_err(|source| IoError::Decode {
                path: self.path.clone(),
                topic: topics[k].to_string(),
                type_name: M::TYPE_NAME.to_string(),
                index: counts[k],
                log_time,
                source,
            })?;
            counts[k] += 1;
            f(k, Stamp(log_time), msg).map_err(|e| {
                stopped = Some(e);
                IoError::Invalid {
                    path: self.path.clone(),
                    what: "stopped by the consumer".into(),
                }
            })
        });
        match (pass, stopped) {
            (_, Some(e)) => Err(e),
            (Err(e), None) => Err(e.into()),
            (Ok(()), None) => Ok(()),
        }
    }

    /// Reads the payloads of `topics` in one pass over the file and holds them until
    /// [`messages`](Self::messages) asks for each topic (once: the payloads are then dropped).
    /// Reading several topics of a compressed bag this way decompresses every chunk once, not
    /// once per topic. Topics the bag does not have are skipped (`messages` names them).
    pub fn preload(&self, topics: &[&str]) -> Result<(), IoError> {
        let ids: Vec<u16> = self
            .channels
            .iter()
            .filter(|(_, c)| topics.contains(&c.topic.as_str()))
            .map(|(&id, _)| id)
            .collect();
        if ids.is_empty() {
            return Ok(());
        }
        let mut read: BTreeMap<u16, Preloaded> =
            ids.iter().map(|&id| (id, Preloaded::default())).collect();
        let mut seq = 0usize;
        self.for_each_message(&ids, |channel, log_time, data| {
            if let Some(p) = read.get_mut(&channel) {
                let start = p.bytes.len();
                p.bytes.extend_from_slice(data);
                p.entries.push((seq, log_time, start..p.bytes.len()));
                seq += 1;
            }
            Ok(())
        })?;
        self.preloaded
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .extend(read);
        Ok(())
    }

    /// Calls `f(channel, log time, payload)` for every message on one of `ids`, in file order,
    /// decompressing only the chunks that may hold one.
    fn for_each_message(
        &self,
        ids: &[u16],
        mut f: impl FnMut(u16, u64, &[u8]) -> Result<(), IoError>,
    ) -> Result<(), IoError> {
        let mcap_err = |what: String| {
            let path = self.path.clone();
            move |source| IoError::Mcap { path, what, source }
        };
        // Loose messages and chunks in file order.
        let mut order: Vec<(usize, Option<usize>)> = self
            .loose_messages
            .iter()
            .map(|r| (r.start, None))
            .chain(
                self.chunks
                    .iter()
                    .enumerate()
                    .map(|(i, c)| (c.body.start, Some(i))),
            )
            .collect();
        order.sort_unstable_by_key(|o| o.0);
        let mut buf = Vec::new();
        let mut loose = self.loose_messages.iter();
        for (start, chunk) in order {
            let Some(i) = chunk else {
                let Some(body) = loose.next() else { continue };
                let at = start - RECORD_FRAMING;
                if let Record::Message { header, data } =
                    mcap::read::parse_record(mcap::records::op::MESSAGE, &self.data[body.clone()])
                        .map_err(mcap_err(format!("message at byte {at}")))?
                {
                    if ids.contains(&header.channel_id) {
                        f(header.channel_id, header.log_time, &data)?;
                    }
                }
                continue;
            };
            let c = &self.chunks[i];
            if c.channels
                .as_ref()
                .is_some_and(|list| !list.iter().any(|id| ids.contains(id)))
            {
                continue;
            }
            let at = start - RECORD_FRAMING;
            let Record::Chunk {
                header,
                data: packed,
            } = mcap::read::parse_record(mcap::records::op::CHUNK, &self.data[c.body.clone()])
                .map_err(mcap_err(format!("chunk at byte {at}")))?
            else {
                unreachable!("parse_record with the chunk opcode gives a chunk");
            };
            decompress_chunk(&header, &packed, &mut buf, &self.path, at)?;
            let inner = records_in(
                &buf,
                0..buf.len(),
                &self.path,
                &format!("chunk at byte {at}"),
            )?;
            for (op, body) in inner {
                if op != mcap::records::op::MESSAGE {
                    continue;
                }
                if let Record::Message { header, data } =
                    mcap::read::parse_record(op, &buf[body])
                        .map_err(mcap_err(format!("message in the chunk at byte {at}")))?
                {
                    if ids.contains(&header.channel_id) {
                        f(header.channel_id, header.log_time, &data)?;
                    }
                }
            }
        }
        Ok(())
    }

    /// The bytes of the first attachment called `name`, if any.
    pub fn attachment(&self, name: &str) -> Result<Option<Vec<u8>>, IoError> {
        Ok(self
            .attachments
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, d)| d.clone()))
    }

    /// The first metadata record called `name`, if any.
    pub fn metadata(&self, name: &str) -> Result<Option<BTreeMap<String, String>>, IoError> {
        Ok(self
            .metadata
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m.clone()))
    }
}

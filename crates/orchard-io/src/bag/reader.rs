//! Reading ROS 2 bags: topics, typed message streams, attachments and metadata.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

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

/// Reads a ROS 2 bag (single MCAP file) held in memory.
///
/// [`open`](Self::open) reads the whole file and indexes it in one pass over its records (chunks
/// are decompressed); message payloads are decoded only when asked for.
#[derive(Debug)]
pub struct BagReader {
    path: PathBuf,
    data: Vec<u8>,
    channels: BTreeMap<u16, ChannelInfo>,
    topics: Vec<TopicSummary>,
    attachments: Vec<(String, Vec<u8>)>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
}

impl BagReader {
    /// Opens and indexes a bag.
    pub fn open(path: &Path) -> Result<Self, IoError> {
        let data = fs::read(path).map_err(|source| IoError::Io {
            path: path.to_path_buf(),
            op: "read",
            source,
        })?;
        let mcap_err = |what: &str| {
            let path = path.to_path_buf();
            let what = what.to_string();
            move |source| IoError::Mcap { path, what, source }
        };

        let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
        let mut channel_records: BTreeMap<u16, mcap::records::Channel> = BTreeMap::new();
        let mut counts: BTreeMap<u16, TopicSummary> = BTreeMap::new();
        let mut attachments = Vec::new();
        let mut metadata = Vec::new();
        let records = mcap::read::ChunkFlattener::new(&data).map_err(mcap_err("file header"))?;
        for record in records {
            match record.map_err(mcap_err("record"))? {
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
                }
                Record::Attachment { header, data, .. } => {
                    attachments.push((header.name, data.into_owned()))
                }
                Record::Metadata(m) => metadata.push((m.name, m.metadata)),
                _ => {}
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

    /// All messages of `topic` decoded as `M`, sorted by log time (ties keep file order).
    ///
    /// Errors if the topic is missing, carries another type or encoding, or a message does not
    /// decode.
    pub fn messages<M: RosMessage>(&self, topic: &str) -> Result<Vec<(Stamp, M)>, IoError> {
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

        let mcap_err = |source| IoError::Mcap {
            path: self.path.clone(),
            what: format!("messages of {topic}"),
            source,
        };
        let mut out = Vec::new();
        let records = mcap::read::ChunkFlattener::new(&self.data).map_err(mcap_err)?;
        for record in records {
            let Record::Message { header, data } = record.map_err(mcap_err)? else {
                continue;
            };
            if !ids.contains(&header.channel_id) {
                continue;
            }
            let msg = crate::cdr::decode::<M>(&data).map_err(|source| IoError::Decode {
                path: self.path.clone(),
                topic: topic.to_string(),
                type_name: M::TYPE_NAME.to_string(),
                index: out.len() as u64,
                log_time: header.log_time,
                source,
            })?;
            out.push((Stamp(header.log_time), msg));
        }
        out.sort_by_key(|(t, _)| *t);
        Ok(out)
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

//! Writing ROS 2 bags: a temporary file beside the target, renamed into place by `finish`.

use std::borrow::Cow;
use std::collections::{BTreeMap, BTreeSet};
use std::fs::{self, File};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use orchard_core::Stamp;

use super::summary::{totals, BagSummary, TopicSummary};
use super::{LIBRARY, MESSAGE_ENCODING, PROFILE, SCHEMA_ENCODING};
use crate::ros::RosMessage;
use crate::IoError;

/// rosbag2's QoS profile of a latched publisher (reliable, transient local, keep last 1), as
/// stored in a channel's `offered_qos_profiles` metadata.
const TRANSIENT_LOCAL_QOS: &str = "- history: 1
  depth: 1
  reliability: 1
  durability: 1
  deadline:
    sec: 2147483647
    nsec: 4294967295
  lifespan:
    sec: 2147483647
    nsec: 4294967295
  liveliness: 1
  liveliness_lease_duration:
    sec: 2147483647
    nsec: 4294967295
  avoid_ros_namespace_conventions: false
";

/// Handle of a topic added to a [`BagWriter`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct TopicId(usize);

struct Topic {
    summary: TopicSummary,
    channel_id: u16,
    sequence: u32,
}

type McapWriter = mcap::Writer<BufWriter<File>>;

/// Writes a ROS 2 bag (single MCAP file).
///
/// Data goes to a hidden temporary file beside the target path; [`BagWriter::finish`] completes
/// the file and renames it into place. A writer dropped without `finish` removes its temporary
/// file, so an interrupted run never leaves a file under the real name.
///
/// ```
/// use orchard_core::Stamp;
/// use orchard_io::{ros::StringMsg, BagReader, BagWriter};
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("demo.mcap");
/// let mut w = BagWriter::create(&path).unwrap();
/// let chatter = w.add_topic::<StringMsg>("/chatter").unwrap();
/// w.write(chatter, Stamp(1_000), &StringMsg { data: "hello".into() }).unwrap();
/// let summary = w.finish().unwrap();
/// assert_eq!(summary.messages, 1);
/// let msgs = BagReader::open(&path).unwrap().messages::<StringMsg>("/chatter").unwrap();
/// assert_eq!(msgs[0].1.data, "hello");
/// ```
pub struct BagWriter {
    path: PathBuf,
    tmp: PathBuf,
    inner: Option<McapWriter>,
    schemas: BTreeMap<&'static str, u16>,
    topics: Vec<Topic>,
    attachments: BTreeSet<String>,
    metadata: BTreeSet<String>,
    finished: bool,
}

impl BagWriter {
    /// Starts a bag that [`finish`](Self::finish) will place at `path`.
    pub fn create(path: &Path) -> Result<Self, IoError> {
        let name = path.file_name().ok_or_else(|| IoError::Invalid {
            path: path.to_path_buf(),
            what: "bag path has no file name".into(),
        })?;
        let tmp = path.with_file_name(format!(".{}.partial", name.to_string_lossy()));
        let file = File::create(&tmp).map_err(|source| IoError::Io {
            path: tmp.clone(),
            op: "create",
            source,
        })?;
        let options = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(LIBRARY)
            .compression(Some(mcap::Compression::Zstd))
            // Single-threaded compression keeps the output independent of the machine.
            .compression_threads(0);
        let inner = match options.create(BufWriter::new(file)) {
            Ok(w) => w,
            Err(source) => {
                let _ = fs::remove_file(&tmp);
                return Err(IoError::Mcap {
                    path: path.to_path_buf(),
                    what: "header".into(),
                    source,
                });
            }
        };
        Ok(BagWriter {
            path: path.to_path_buf(),
            tmp,
            inner: Some(inner),
            schemas: BTreeMap::new(),
            topics: Vec::new(),
            attachments: BTreeSet::new(),
            metadata: BTreeSet::new(),
            finished: false,
        })
    }

    /// The path the finished bag will have.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn mcap_err(&self, what: impl Into<String>) -> impl FnOnce(mcap::McapError) -> IoError {
        let path = self.path.clone();
        let what = what.into();
        move |source| IoError::Mcap { path, what, source }
    }

    fn inner(&mut self) -> Result<&mut McapWriter, IoError> {
        self.inner.as_mut().ok_or_else(|| IoError::Invalid {
            path: self.path.clone(),
            what: "bag writer already closed".into(),
        })
    }

    /// Adds a topic carrying messages of type `M`; the schema of `M` is stored once per type.
    ///
    /// Adding the same topic again with the same type returns the same id; with another type
    /// it is an [`IoError::TypeMismatch`].
    pub fn add_topic<M: RosMessage>(&mut self, topic: &str) -> Result<TopicId, IoError> {
        self.add_topic_with_metadata::<M>(topic, BTreeMap::new())
    }

    /// Adds a latched topic (`/tf_static`, maps): its channel carries rosbag2's
    /// `offered_qos_profiles` with transient-local durability, so `ros2 bag play` republishes it
    /// the way late subscribers expect.
    pub fn add_latched_topic<M: RosMessage>(&mut self, topic: &str) -> Result<TopicId, IoError> {
        let mut meta = BTreeMap::new();
        meta.insert(
            "offered_qos_profiles".to_string(),
            TRANSIENT_LOCAL_QOS.to_string(),
        );
        self.add_topic_with_metadata::<M>(topic, meta)
    }

    fn add_topic_with_metadata<M: RosMessage>(
        &mut self,
        topic: &str,
        metadata: BTreeMap<String, String>,
    ) -> Result<TopicId, IoError> {
        if topic.is_empty() {
            return Err(IoError::Invalid {
                path: self.path.clone(),
                what: "empty topic name".into(),
            });
        }
        if let Some(i) = self.topics.iter().position(|t| t.summary.topic == topic) {
            let actual = &self.topics[i].summary.type_name;
            if actual != M::TYPE_NAME {
                return Err(IoError::TypeMismatch {
                    path: self.path.clone(),
                    topic: topic.to_string(),
                    expected: M::TYPE_NAME.to_string(),
                    actual: actual.clone(),
                });
            }
            return Ok(TopicId(i));
        }
        let schema_id = match self.schemas.get(M::TYPE_NAME) {
            Some(&id) => id,
            None => {
                let err = self.mcap_err(format!("schema {}", M::TYPE_NAME));
                let id = self
                    .inner()?
                    .add_schema(M::TYPE_NAME, SCHEMA_ENCODING, M::DEFINITION.as_bytes())
                    .map_err(err)?;
                self.schemas.insert(M::TYPE_NAME, id);
                id
            }
        };
        let err = self.mcap_err(format!("channel {topic}"));
        let channel_id = self
            .inner()?
            .add_channel(schema_id, topic, MESSAGE_ENCODING, &metadata)
            .map_err(err)?;
        self.topics.push(Topic {
            summary: TopicSummary::new(topic, M::TYPE_NAME),
            channel_id,
            sequence: 0,
        });
        Ok(TopicId(self.topics.len() - 1))
    }

    /// Writes one message; `log_time` is used as both log and publish time (for sensor data
    /// usually the header stamp).
    pub fn write<M: RosMessage>(
        &mut self,
        topic: TopicId,
        log_time: Stamp,
        msg: &M,
    ) -> Result<(), IoError> {
        let Some(t) = self.topics.get(topic.0) else {
            return Err(IoError::UnknownTopicId {
                path: self.path.clone(),
                id: topic.0,
            });
        };
        if t.summary.type_name != M::TYPE_NAME {
            return Err(IoError::TypeMismatch {
                path: self.path.clone(),
                topic: t.summary.topic.clone(),
                expected: t.summary.type_name.clone(),
                actual: M::TYPE_NAME.to_string(),
            });
        }
        let data = crate::cdr::encode(msg).map_err(|source| IoError::Encode {
            path: self.path.clone(),
            topic: t.summary.topic.clone(),
            source,
        })?;
        let header = mcap::records::MessageHeader {
            channel_id: t.channel_id,
            sequence: t.sequence,
            log_time: log_time.0,
            publish_time: log_time.0,
        };
        let err = self.mcap_err(format!("message on {}", t.summary.topic));
        self.inner()?
            .write_to_known_channel(&header, &data)
            .map_err(err)?;
        let t = &mut self.topics[topic.0];
        t.sequence = t.sequence.wrapping_add(1);
        t.summary.record(log_time);
        Ok(())
    }

    /// Stores a file (e.g. the world description) as an MCAP attachment. Names must be unique.
    pub fn attach(
        &mut self,
        name: &str,
        media_type: &str,
        data: &[u8],
        log_time: Stamp,
    ) -> Result<(), IoError> {
        if !self.attachments.insert(name.to_string()) {
            return Err(IoError::Invalid {
                path: self.path.clone(),
                what: format!("attachment {name:?} added twice"),
            });
        }
        let attachment = mcap::Attachment {
            log_time: log_time.0,
            // No wall-clock time: the output must depend on the inputs only.
            create_time: log_time.0,
            name: name.to_string(),
            media_type: media_type.to_string(),
            data: Cow::Borrowed(data),
        };
        let err = self.mcap_err(format!("attachment {name}"));
        self.inner()?.attach(&attachment).map_err(err)
    }

    /// Stores a string map as an MCAP metadata record. Names must be unique.
    pub fn metadata(&mut self, name: &str, map: &BTreeMap<String, String>) -> Result<(), IoError> {
        if !self.metadata.insert(name.to_string()) {
            return Err(IoError::Invalid {
                path: self.path.clone(),
                what: format!("metadata {name:?} added twice"),
            });
        }
        let record = mcap::records::Metadata {
            name: name.to_string(),
            metadata: map.clone(),
        };
        let err = self.mcap_err(format!("metadata {name}"));
        self.inner()?.write_metadata(&record).map_err(err)
    }

    /// Completes the file (summary section and footer), renames it into place and reports what
    /// it holds.
    pub fn finish(mut self) -> Result<BagSummary, IoError> {
        let err = self.mcap_err("summary");
        let mut inner = self.inner.take().ok_or_else(|| IoError::Invalid {
            path: self.path.clone(),
            what: "bag writer already closed".into(),
        })?;
        inner.finish().map_err(err)?;
        let file = inner.into_inner().into_inner().map_err(|e| IoError::Io {
            path: self.tmp.clone(),
            op: "write",
            source: e.into_error(),
        })?;
        file.sync_all().map_err(|source| IoError::Io {
            path: self.tmp.clone(),
            op: "sync",
            source,
        })?;
        drop(file);
        fs::rename(&self.tmp, &self.path).map_err(|source| IoError::Io {
            path: self.path.clone(),
            op: "rename into place",
            source,
        })?;
        self.finished = true;
        let bytes = fs::metadata(&self.path)
            .map_err(|source| IoError::Io {
                path: self.path.clone(),
                op: "stat",
                source,
            })?
            .len();
        let topics: Vec<TopicSummary> = self.topics.iter().map(|t| t.summary.clone()).collect();
        let (messages, start, end) = totals(&topics);
        Ok(BagSummary {
            path: self.path.clone(),
            messages,
            topics,
            start,
            end,
            bytes,
        })
    }
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        if self.finished {
            return;
        }
        if let Some(w) = self.inner.take() {
            // Close the file without writing a summary; it is removed just below.
            drop(w.into_inner());
        }
        let _ = fs::remove_file(&self.tmp);
    }
}

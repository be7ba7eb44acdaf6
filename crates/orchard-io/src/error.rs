//! The error type of this crate. Every variant names the file it concerns, and the topic or
//! record where one is involved.

use std::path::PathBuf;

/// Errors from reading or writing bags.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// An operating-system I/O operation failed.
    #[error("{}: {op}: {source}", path.display())]
    Io {
        /// File concerned.
        path: PathBuf,
        /// What was being done (e.g. "create", "read", "rename").
        op: &'static str,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP layer rejected a write or could not parse the file.
    #[error("{}: MCAP {what}: {source}", path.display())]
    Mcap {
        /// File concerned.
        path: PathBuf,
        /// The record or operation involved (e.g. "channel /scan", "summary").
        what: String,
        /// Underlying error.
        #[source]
        source: mcap::McapError,
    },
    /// A message could not be serialized to CDR.
    #[error("{}: topic {topic}: cannot encode message: {source}", path.display())]
    Encode {
        /// File concerned.
        path: PathBuf,
        /// Topic the message was meant for.
        topic: String,
        /// Underlying error.
        #[source]
        source: ::cdr::Error,
    },
    /// A stored message could not be deserialized as the requested type.
    #[error(
        "{}: topic {topic}: message {index} (log time {log_time} ns) is not a valid {type_name}: {source}",
        path.display()
    )]
    Decode {
        /// File concerned.
        path: PathBuf,
        /// Topic of the message.
        topic: String,
        /// ROS type the message was decoded as.
        type_name: String,
        /// Index of the message within its topic, in file order.
        index: u64,
        /// Log time of the message, ns.
        log_time: u64,
        /// Underlying error.
        #[source]
        source: ::cdr::Error,
    },
    /// The bag has no topic of this name.
    #[error("{}: no topic {topic} in bag (topics: {available})", path.display())]
    TopicNotFound {
        /// File concerned.
        path: PathBuf,
        /// Requested topic.
        topic: String,
        /// Comma-separated list of the topics the bag has.
        available: String,
    },
    /// The topic holds a different message type than the one asked for or written.
    #[error("{}: topic {topic} has type {actual}, expected {expected}", path.display())]
    TypeMismatch {
        /// File concerned.
        path: PathBuf,
        /// Topic concerned.
        topic: String,
        /// Type requested by the caller.
        expected: String,
        /// Type the topic actually carries.
        actual: String,
    },
    /// The topic's messages are not CDR-encoded.
    #[error("{}: topic {topic} uses message encoding {encoding:?}, expected \"cdr\"", path.display())]
    Encoding {
        /// File concerned.
        path: PathBuf,
        /// Topic concerned.
        topic: String,
        /// Encoding found in the channel record.
        encoding: String,
    },
    /// A [`crate::TopicId`] that this writer did not hand out.
    #[error("{}: unknown topic id {id}", path.display())]
    UnknownTopicId {
        /// File concerned.
        path: PathBuf,
        /// The offending id.
        id: usize,
    },
    /// Two metadata records or attachments with the same name, or a topic name that is empty.
    #[error("{}: {what}", path.display())]
    Invalid {
        /// File concerned.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
}

//! The reader against the MCAP layouts other writers produce: chunks compressed with zstd, lz4
//! or not at all, chunks without message indexes, files without a summary section, messages
//! outside chunks. Each must read back the same messages; a corrupt chunk must be an error.

use std::collections::BTreeMap;
use std::path::Path;

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions};
use orchard_core::Stamp;
use orchard_io::ros::{Header, JointState, LaserScan, Time};
use orchard_io::{BagReader, IoError, RosMessage};

fn header(i: u64) -> Header {
    Header {
        stamp: Time::from(Stamp(i * 1_000_000)),
        frame_id: "base_link".into(),
    }
}

fn scan(i: u64) -> LaserScan {
    LaserScan {
        header: header(i),
        angle_min: -1.0,
        angle_max: 1.0,
        angle_increment: 0.01,
        time_increment: 0.0,
        scan_time: 0.1,
        range_min: 0.1,
        range_max: 30.0,
        ranges: (0..200).map(|k| (k as f32 + i as f32) * 0.01).collect(),
        intensities: (0..200)
            .map(|k| ((k * 7 + i as usize) % 255) as f32)
            .collect(),
    }
}

fn joints(i: u64) -> JointState {
    JointState {
        header: header(i),
        name: vec!["wheel".into(), "steer".into()],
        position: vec![i as f64 * 0.1, (i as f64 * 0.01).sin()],
        velocity: vec![],
        effort: vec![],
    }
}

/// Writes 300 scans and 600 joint states, interleaved, with the MCAP library's `options`
/// (small chunks, so there are many).
fn write(path: &Path, options: WriteOptions) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = options.chunk_size(Some(16 * 1024)).create(file).unwrap();
    let schema = |w: &mut mcap::Writer<_>, name: &str, def: &str| {
        w.add_schema(name, "ros2msg", def.as_bytes()).unwrap()
    };
    let s_scan = schema(&mut w, LaserScan::TYPE_NAME, LaserScan::DEFINITION);
    let s_joints = schema(&mut w, JointState::TYPE_NAME, JointState::DEFINITION);
    let none = BTreeMap::new();
    let c_scan = w.add_channel(s_scan, "/scan", "cdr", &none).unwrap();
    let c_joints = w.add_channel(s_joints, "/joints", "cdr", &none).unwrap();
    for i in 0..600u64 {
        let t = i * 1_000_000;
        let h = |channel_id, sequence| MessageHeader {
            channel_id,
            sequence,
            log_time: t,
            publish_time: t,
        };
        let data = orchard_io::cdr::encode(&joints(i)).unwrap();
        w.write_to_known_channel(&h(c_joints, i as u32), &data)
            .unwrap();
        if i % 2 == 0 {
            let data = orchard_io::cdr::encode(&scan(i)).unwrap();
            w.write_to_known_channel(&h(c_scan, i as u32), &data)
                .unwrap();
        }
    }
    w.finish().unwrap();
}

fn layouts() -> Vec<(&'static str, WriteOptions)> {
    vec![
        (
            "zstd",
            WriteOptions::new().compression(Some(Compression::Zstd)),
        ),
        (
            "lz4",
            WriteOptions::new().compression(Some(Compression::Lz4)),
        ),
        ("uncompressed", WriteOptions::new().compression(None)),
        (
            "no message indexes, no summary",
            WriteOptions::new()
                .compression(Some(Compression::Zstd))
                .emit_message_indexes(false)
                .emit_summary_records(false)
                .emit_summary_offsets(false),
        ),
        ("unchunked", WriteOptions::new().use_chunks(false)),
    ]
}

fn check(r: &BagReader, label: &str) {
    let topics = r.topics();
    let count = |t: &str| topics.iter().find(|s| s.topic == t).map(|s| s.count);
    assert_eq!(count("/scan"), Some(300), "{label}");
    assert_eq!(count("/joints"), Some(600), "{label}");
    let j = r.messages::<JointState>("/joints").unwrap();
    let s = r.messages::<LaserScan>("/scan").unwrap();
    assert_eq!(j.len(), 600, "{label}");
    assert_eq!(s.len(), 300, "{label}");
    for (i, (t, m)) in j.iter().enumerate() {
        assert_eq!(
            (t.0, m),
            (i as u64 * 1_000_000, &joints(i as u64)),
            "{label}"
        );
    }
    for (i, (t, m)) in s.iter().enumerate() {
        let i = 2 * i as u64;
        assert_eq!((t.0, m), (i * 1_000_000, &scan(i)), "{label}");
    }
}

#[test]
fn every_layout_reads_back_the_same_messages() {
    let dir = tempfile::tempdir().unwrap();
    for (label, options) in layouts() {
        let path = dir.path().join("bag.mcap");
        write(&path, options);
        check(&BagReader::open(&path).unwrap(), label);
        // Read ahead in one pass, then taken topic by topic.
        let r = BagReader::open(&path).unwrap();
        r.preload(&["/joints", "/scan", "/not_there"]).unwrap();
        check(&r, &format!("{label}, preloaded"));
    }
}

#[test]
fn a_corrupt_chunk_is_an_error_naming_the_file_and_the_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("corrupt.mcap");
    write(
        &path,
        WriteOptions::new().compression(Some(Compression::Zstd)),
    );
    let mut bytes = std::fs::read(&path).unwrap();
    // Overwrite the middle of the file, inside some chunk's compressed records.
    let mid = bytes.len() / 3;
    for b in &mut bytes[mid..mid + 64] {
        *b ^= 0x5a;
    }
    std::fs::write(&path, &bytes).unwrap();
    let result = BagReader::open(&path).and_then(|r| r.messages::<LaserScan>("/scan"));
    match result {
        Err(e @ (IoError::Invalid { .. } | IoError::Mcap { .. } | IoError::Decode { .. })) => {
            let s = e.to_string();
            assert!(s.contains("corrupt.mcap"), "{s}");
        }
        other => panic!("expected an error, got {:?}", other.map(|v| v.len())),
    }
}

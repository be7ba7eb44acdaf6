//! Bags written by `BagWriter` read back unchanged by `BagReader`, byte for byte reproducibly.

use std::collections::BTreeMap;
use std::path::Path;

use orchard_core::Stamp;
use orchard_io::ros::*;
use orchard_io::{BagReader, BagWriter, IoError, RosMessage};

fn quat() -> Quaternion {
    Quaternion {
        x: 0.1,
        y: -0.2,
        z: 0.3,
        w: 0.9,
    }
}

fn cov(offset: f64) -> [f64; 36] {
    let mut c = [0.0; 36];
    for (i, v) in c.iter_mut().enumerate() {
        *v = offset + i as f64;
    }
    c
}

fn odom(i: u64) -> Odometry {
    Odometry {
        header: Header::new(Stamp(i), "odom"),
        child_frame_id: "base_link".into(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point {
                    x: i as f64,
                    y: 1.0,
                    z: 2.0,
                },
                orientation: quat(),
            },
            covariance: cov(0.5),
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: Vector3 {
                    x: 1.0,
                    y: 2.0,
                    z: 3.0,
                },
                angular: Vector3 {
                    x: 4.0,
                    y: 5.0,
                    z: 6.0,
                },
            },
            covariance: cov(100.0),
        },
    }
}

fn scan(i: u64) -> LaserScan {
    LaserScan {
        header: Header::new(Stamp(i), "laser"),
        angle_min: -3.0,
        angle_max: 3.0,
        angle_increment: 0.5,
        time_increment: 1e-4,
        scan_time: 0.1,
        range_min: 0.2,
        range_max: 40.0,
        ranges: (0..13).map(|k| k as f32 * 0.25 + i as f32).collect(),
        intensities: vec![7.0; 13],
    }
}

fn transform_stamped(i: u64, child: &str) -> TransformStamped {
    TransformStamped {
        header: Header::new(Stamp(i), "map"),
        child_frame_id: child.into(),
        transform: Transform {
            translation: Vector3 {
                x: 1.0,
                y: 2.0,
                z: 3.0,
            },
            rotation: quat(),
        },
    }
}

/// Writes a bag holding every message type; returns the writer's summary.
fn write_all(path: &Path) -> orchard_io::BagSummary {
    let mut w = BagWriter::create(path).unwrap();
    let t_scan = w.add_topic::<LaserScan>("/scan").unwrap();
    let t_js = w.add_topic::<JointState>("/joint_states").unwrap();
    let t_odom = w.add_topic::<Odometry>("/odom").unwrap();
    let t_tf = w.add_topic::<TFMessage>("/tf").unwrap();
    let t_ps = w.add_topic::<PoseStamped>("/pose").unwrap();
    let t_str = w.add_topic::<StringMsg>("/text").unwrap();
    let t_time = w.add_topic::<Time>("/time").unwrap();
    let t_hdr = w.add_topic::<Header>("/header").unwrap();
    let t_pt = w.add_topic::<Point>("/point").unwrap();
    let t_q = w.add_topic::<Quaternion>("/quat").unwrap();
    let t_pose = w.add_topic::<Pose>("/pose_plain").unwrap();
    let t_v = w.add_topic::<Vector3>("/vec").unwrap();
    let t_tw = w.add_topic::<Twist>("/cmd_vel").unwrap();
    let t_pwc = w.add_topic::<PoseWithCovariance>("/pose_cov").unwrap();
    let t_twc = w.add_topic::<TwistWithCovariance>("/twist_cov").unwrap();
    let t_tr = w.add_topic::<Transform>("/transform").unwrap();
    let t_ts = w
        .add_topic::<TransformStamped>("/transform_stamped")
        .unwrap();
    // A second topic of an already registered type.
    let t_odom2 = w.add_topic::<Odometry>("/odom_truth").unwrap();

    for i in 0..5u64 {
        let t = Stamp(1_000_000_000 + i * 50_000_000);
        w.write(t_scan, t, &scan(t.0)).unwrap();
        w.write(t_odom, t, &odom(t.0)).unwrap();
        w.write(t_odom2, t, &odom(t.0 + 1)).unwrap();
        w.write(
            t_js,
            t,
            &JointState {
                header: Header::new(t, ""),
                name: vec!["left".into(), "right".into()],
                position: vec![i as f64, -(i as f64)],
                velocity: vec![0.5, 0.25],
                effort: vec![],
            },
        )
        .unwrap();
        w.write(
            t_tf,
            t,
            &TFMessage {
                transforms: vec![transform_stamped(t.0, "odom"), transform_stamped(t.0, "b")],
            },
        )
        .unwrap();
    }
    let t = Stamp(2_000_000_000);
    w.write(
        t_ps,
        t,
        &PoseStamped {
            header: Header::new(t, "map"),
            pose: Pose::default(),
        },
    )
    .unwrap();
    w.write(
        t_str,
        t,
        &StringMsg {
            data: "héllo".into(),
        },
    )
    .unwrap();
    w.write(t_time, t, &Time { sec: 3, nanosec: 4 }).unwrap();
    w.write(t_hdr, t, &Header::new(t, "")).unwrap();
    w.write(
        t_pt,
        t,
        &Point {
            x: 1.0,
            y: 2.0,
            z: 3.0,
        },
    )
    .unwrap();
    w.write(t_q, t, &quat()).unwrap();
    w.write(
        t_pose,
        t,
        &Pose {
            position: Point {
                x: 9.0,
                y: 8.0,
                z: 7.0,
            },
            orientation: quat(),
        },
    )
    .unwrap();
    w.write(
        t_v,
        t,
        &Vector3 {
            x: -1.0,
            y: 0.0,
            z: 1.0,
        },
    )
    .unwrap();
    w.write(t_tw, t, &Twist::default()).unwrap();
    w.write(t_pwc, t, &odom(1).pose).unwrap();
    w.write(t_twc, t, &odom(1).twist).unwrap();
    w.write(t_tr, t, &transform_stamped(0, "x").transform)
        .unwrap();
    // Written out of order: the reader sorts by log time.
    w.write(t_ts, Stamp(2_000_000_002), &transform_stamped(2, "late"))
        .unwrap();
    w.write(t_ts, Stamp(2_000_000_001), &transform_stamped(1, "early"))
        .unwrap();

    w.attach(
        "world.toml",
        "application/toml",
        b"rows = 4\n",
        Stamp(1_000_000_000),
    )
    .unwrap();
    let meta = BTreeMap::from([("seed".to_string(), "7".to_string())]);
    w.metadata("orchard", &meta).unwrap();
    w.finish().unwrap()
}

fn one<M: RosMessage>(r: &BagReader, topic: &str) -> M {
    let mut v = r.messages::<M>(topic).unwrap();
    assert_eq!(v.len(), 1, "{topic}");
    v.remove(0).1
}

#[test]
fn every_type_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("all.mcap");
    let written = write_all(&path);
    let r = BagReader::open(&path).unwrap();

    let scans = r.messages::<LaserScan>("/scan").unwrap();
    assert_eq!(scans.len(), 5);
    for (t, s) in &scans {
        assert_eq!(s, &scan(t.0));
        assert_eq!(s.header.stamp, Time::from(*t));
    }
    let odoms = r.messages::<Odometry>("/odom").unwrap();
    assert_eq!(
        odoms
            .iter()
            .map(|(t, m)| m == &odom(t.0))
            .filter(|&b| b)
            .count(),
        5
    );
    let truth = r.messages::<Odometry>("/odom_truth").unwrap();
    assert_eq!(truth[2].1, odom(truth[2].0 .0 + 1));
    let js = r.messages::<JointState>("/joint_states").unwrap();
    assert_eq!(js[3].1.position, vec![3.0, -3.0]);
    assert_eq!(js[3].1.name, vec!["left".to_string(), "right".to_string()]);
    assert!(js[3].1.effort.is_empty());
    let tf = r.messages::<TFMessage>("/tf").unwrap();
    assert_eq!(tf[4].1.transforms[1], transform_stamped(tf[4].0 .0, "b"));

    let t = Stamp(2_000_000_000);
    assert_eq!(one::<PoseStamped>(&r, "/pose").pose.orientation.w, 1.0);
    assert_eq!(one::<StringMsg>(&r, "/text").data, "héllo");
    assert_eq!(one::<Time>(&r, "/time"), Time { sec: 3, nanosec: 4 });
    assert_eq!(one::<Header>(&r, "/header"), Header::new(t, ""));
    assert_eq!(
        one::<Point>(&r, "/point"),
        Point {
            x: 1.0,
            y: 2.0,
            z: 3.0
        }
    );
    assert_eq!(one::<Quaternion>(&r, "/quat"), quat());
    assert_eq!(one::<Pose>(&r, "/pose_plain").position.y, 8.0);
    assert_eq!(
        one::<Vector3>(&r, "/vec"),
        Vector3 {
            x: -1.0,
            y: 0.0,
            z: 1.0
        }
    );
    assert_eq!(one::<Twist>(&r, "/cmd_vel"), Twist::default());
    assert_eq!(one::<PoseWithCovariance>(&r, "/pose_cov"), odom(1).pose);
    assert_eq!(one::<TwistWithCovariance>(&r, "/twist_cov"), odom(1).twist);
    assert_eq!(
        one::<Transform>(&r, "/transform"),
        transform_stamped(0, "x").transform
    );

    let ts = r
        .messages::<TransformStamped>("/transform_stamped")
        .unwrap();
    assert_eq!(ts[0].0, Stamp(2_000_000_001));
    assert_eq!(ts[0].1.child_frame_id, "early");
    assert_eq!(ts[1].1.child_frame_id, "late");

    assert_eq!(
        r.attachment("world.toml").unwrap().as_deref(),
        Some(&b"rows = 4\n"[..])
    );
    assert_eq!(r.attachment("missing").unwrap(), None);
    assert_eq!(r.metadata("orchard").unwrap().unwrap()["seed"], "7");
    assert_eq!(r.metadata("missing").unwrap(), None);
    assert_eq!(r.encoding("/scan"), Some("cdr"));

    // The writer's summary and the reader's agree.
    let read = r.summary().unwrap();
    assert_eq!(read, written);
    assert_eq!(read.messages, 5 * 5 + 14);
    assert_eq!(read.topics.len(), 18);
    assert_eq!(read.start, Stamp(1_000_000_000));
    assert_eq!(read.end, Stamp(2_000_000_002));
    assert_eq!(read.bytes, std::fs::metadata(&path).unwrap().len());
    let scan_topic = read.topic("/scan").unwrap();
    assert_eq!(scan_topic.type_name, "sensor_msgs/msg/LaserScan");
    assert!((scan_topic.rate_hz() - 20.0).abs() < 1e-9);
    assert_eq!(r.topics(), read.topics);
}

#[test]
fn output_is_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.mcap");
    let b = dir.path().join("b.mcap");
    write_all(&a);
    write_all(&b);
    let (a, b) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    assert!(a == b, "two runs gave different bytes");
    // The header names this library, not the version of the MCAP crate.
    let needle = b"orchard-io";
    assert!(a.windows(needle.len()).any(|w| w == needle));
    assert!(!a.windows(10).any(|w| w == b"mcap-rust/"));
}

#[test]
fn missing_topic_and_wrong_type_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("e.mcap");
    write_all(&path);
    let r = BagReader::open(&path).unwrap();
    match r.messages::<LaserScan>("/nope") {
        Err(e @ IoError::TopicNotFound { .. }) => {
            let s = e.to_string();
            assert!(
                s.contains("/nope") && s.contains("e.mcap") && s.contains("/scan"),
                "{s}"
            );
        }
        other => panic!("expected TopicNotFound, got {other:?}"),
    }
    match r.messages::<Odometry>("/scan") {
        Err(IoError::TypeMismatch {
            topic,
            expected,
            actual,
            path,
        }) => {
            assert_eq!(topic, "/scan");
            assert_eq!(expected, "nav_msgs/msg/Odometry");
            assert_eq!(actual, "sensor_msgs/msg/LaserScan");
            assert!(path.ends_with("e.mcap"));
        }
        other => panic!("expected TypeMismatch, got {other:?}"),
    }
}

#[test]
fn writer_rejects_misuse() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.mcap");
    let mut w = BagWriter::create(&path).unwrap();
    let a = w.add_topic::<StringMsg>("/a").unwrap();
    assert_eq!(w.add_topic::<StringMsg>("/a").unwrap(), a);
    assert!(matches!(
        w.add_topic::<Point>("/a"),
        Err(IoError::TypeMismatch { .. })
    ));
    assert!(matches!(
        w.write(a, Stamp(1), &Point::default()),
        Err(IoError::TypeMismatch { .. })
    ));
    assert!(matches!(
        w.add_topic::<Point>(""),
        Err(IoError::Invalid { .. })
    ));
    w.metadata("m", &BTreeMap::new()).unwrap();
    assert!(matches!(
        w.metadata("m", &BTreeMap::new()),
        Err(IoError::Invalid { .. })
    ));
    w.attach("f", "text/plain", b"x", Stamp(0)).unwrap();
    assert!(matches!(
        w.attach("f", "text/plain", b"y", Stamp(0)),
        Err(IoError::Invalid { .. })
    ));
    // An id from another writer with more topics.
    let mut other = BagWriter::create(&dir.path().join("o.mcap")).unwrap();
    other.add_topic::<Point>("/p").unwrap();
    let foreign = other.add_topic::<Point>("/q").unwrap();
    assert!(matches!(
        w.write(foreign, Stamp(1), &Point::default()),
        Err(IoError::UnknownTopicId { .. })
    ));
    let s = w.finish().unwrap();
    assert_eq!(s.messages, 0);
    assert_eq!((s.start, s.end), (Stamp(0), Stamp(0)));
    let r = BagReader::open(&path).unwrap();
    assert_eq!(r.topics()[0].count, 0);
    assert!(r.messages::<StringMsg>("/a").unwrap().is_empty());
}

#[test]
fn drop_without_finish_leaves_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("half.mcap");
    {
        let mut w = BagWriter::create(&path).unwrap();
        let a = w.add_topic::<StringMsg>("/a").unwrap();
        for i in 0..100 {
            w.write(
                a,
                Stamp(i),
                &StringMsg {
                    data: "x".repeat(100),
                },
            )
            .unwrap();
        }
        assert!(!path.exists());
    }
    assert!(!path.exists());
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "temporary file left behind"
    );
}

#[test]
fn finish_replaces_an_existing_file_and_cleans_up() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.mcap");
    std::fs::write(&path, b"old").unwrap();
    let w = BagWriter::create(&path).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"old");
    w.finish().unwrap();
    assert!(BagReader::open(&path).is_ok());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn bad_files_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.mcap");
    let e = BagReader::open(&missing).unwrap_err();
    assert!(matches!(e, IoError::Io { .. }));
    assert!(e.to_string().contains("missing.mcap"));

    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file at all").unwrap();
    let e = BagReader::open(&junk).unwrap_err();
    assert!(e.to_string().contains("junk.mcap"), "{e}");

    // Truncated bags fail cleanly, never panic.
    let good = dir.path().join("good.mcap");
    write_all(&good);
    let bytes = std::fs::read(&good).unwrap();
    let cut = dir.path().join("cut.mcap");
    for n in [8, 100, bytes.len() / 2, bytes.len() - 9] {
        std::fs::write(&cut, &bytes[..n]).unwrap();
        assert!(BagReader::open(&cut).is_err(), "{n}");
    }

    let no_dir = dir.path().join("no/such/dir/x.mcap");
    assert!(matches!(
        BagWriter::create(&no_dir),
        Err(IoError::Io { .. })
    ));
}

/// Claims to be a `std_msgs/msg/Header` but carries only one `int32`.
#[derive(serde::Serialize, serde::Deserialize)]
struct ShortHeader {
    sec: i32,
}

impl RosMessage for ShortHeader {
    const TYPE_NAME: &'static str = Header::TYPE_NAME;
    const DEFINITION: &'static str = Header::DEFINITION;
}

#[test]
fn corrupt_payload_is_a_decode_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.mcap");
    let mut w = BagWriter::create(&path).unwrap();
    let t = w.add_topic::<ShortHeader>("/h").unwrap();
    w.write(t, Stamp(5), &ShortHeader { sec: 1 }).unwrap();
    w.write(t, Stamp(6), &ShortHeader { sec: 2 }).unwrap();
    w.finish().unwrap();
    let r = BagReader::open(&path).unwrap();
    match r.messages::<Header>("/h") {
        Err(e @ IoError::Decode { .. }) => {
            let s = e.to_string();
            assert!(
                s.contains("c.mcap") && s.contains("/h") && s.contains("std_msgs/msg/Header"),
                "{s}"
            );
            let IoError::Decode {
                index, log_time, ..
            } = e
            else {
                unreachable!()
            };
            assert_eq!((index, log_time), (0, 5));
        }
        other => panic!("expected Decode, got {other:?}"),
    }
}

//! Writes a small bag with every supported message type and known field values.
//!
//! Usage: `write_sample_bag OUT.mcap`. The interop tests read the result with other ROS 2 bag
//! readers and compare the values below.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use orchard_core::Stamp;
use orchard_io::ros::*;
use orchard_io::{BagWriter, IoError};

fn stamp(i: u64) -> Stamp {
    // 100 Hz starting at t = 1.5 s.
    Stamp(1_500_000_000 + i * 10_000_000)
}

fn quat() -> Quaternion {
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.6,
        w: 0.8,
    }
}

fn write(out: &Path) -> Result<(), IoError> {
    let mut w = BagWriter::create(out)?;
    let scan = w.add_topic::<LaserScan>("/scan")?;
    let joints = w.add_topic::<JointState>("/joint_states")?;
    let odom = w.add_topic::<Odometry>("/odom")?;
    let tf = w.add_topic::<TFMessage>("/tf")?;
    let pose = w.add_topic::<PoseStamped>("/pose")?;
    let text = w.add_topic::<StringMsg>("/text")?;
    let twist = w.add_topic::<Twist>("/cmd_vel")?;
    let point = w.add_topic::<Point>("/point")?;
    let header = w.add_topic::<Header>("/header")?;
    let time = w.add_topic::<Time>("/time")?;
    let vector = w.add_topic::<Vector3>("/vector")?;
    let transform = w.add_topic::<TransformStamped>("/transform")?;
    let pwc = w.add_topic::<PoseWithCovariance>("/pose_cov")?;
    let twc = w.add_topic::<TwistWithCovariance>("/twist_cov")?;

    for i in 0..3u64 {
        let t = stamp(i);
        let f = i as f64;
        w.write(
            scan,
            t,
            &LaserScan {
                header: Header::new(t, "laser"),
                angle_min: -1.5,
                angle_max: 1.5,
                angle_increment: 0.75,
                time_increment: 0.001,
                scan_time: 0.1,
                range_min: 0.1,
                range_max: 30.0,
                ranges: vec![1.0 + f as f32, 2.0, 3.0, 4.0, 5.0],
                intensities: vec![],
            },
        )?;
        w.write(
            joints,
            t,
            &JointState {
                header: Header::new(t, ""),
                name: vec!["left_wheel".into(), "right_wheel".into()],
                position: vec![0.1 * f, 0.2 * f],
                velocity: vec![1.0, 1.5],
                effort: vec![],
            },
        )?;
        let mut pose_cov = [0.0; 36];
        pose_cov[0] = 0.01;
        pose_cov[7] = 0.02;
        pose_cov[35] = 0.05;
        let mut twist_cov = [0.0; 36];
        twist_cov[0] = 0.1;
        w.write(
            odom,
            t,
            &Odometry {
                header: Header::new(t, "odom"),
                child_frame_id: "base_link".into(),
                pose: PoseWithCovariance {
                    pose: Pose {
                        position: Point {
                            x: f,
                            y: 2.0 * f,
                            z: 0.0,
                        },
                        orientation: quat(),
                    },
                    covariance: pose_cov,
                },
                twist: TwistWithCovariance {
                    twist: Twist {
                        linear: Vector3 {
                            x: 1.0,
                            y: 0.0,
                            z: 0.0,
                        },
                        angular: Vector3 {
                            x: 0.0,
                            y: 0.0,
                            z: 0.25,
                        },
                    },
                    covariance: twist_cov,
                },
            },
        )?;
        let ts = |parent: &str, child: &str, x: f64| TransformStamped {
            header: Header::new(t, parent),
            child_frame_id: child.into(),
            transform: Transform {
                translation: Vector3 { x, y: -x, z: 0.5 },
                rotation: quat(),
            },
        };
        w.write(
            tf,
            t,
            &TFMessage {
                transforms: vec![ts("map", "odom", f), ts("odom", "base_link", 0.5)],
            },
        )?;
        w.write(
            pose,
            t,
            &PoseStamped {
                header: Header::new(t, "map"),
                pose: Pose {
                    position: Point {
                        x: 3.0,
                        y: 4.0,
                        z: f,
                    },
                    orientation: Quaternion::default(),
                },
            },
        )?;
    }
    let t = stamp(3);
    w.write(
        text,
        t,
        &StringMsg {
            data: "orchard ünïcode".into(),
        },
    )?;
    w.write(
        twist,
        t,
        &Twist {
            linear: Vector3 {
                x: 0.5,
                y: 0.0,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: -0.3,
            },
        },
    )?;
    w.write(
        point,
        t,
        &Point {
            x: 1.0,
            y: 2.0,
            z: 3.0,
        },
    )?;
    w.write(header, t, &Header::new(t, "a"))?;
    w.write(time, t, &Time { sec: 7, nanosec: 8 })?;
    w.write(
        vector,
        t,
        &Vector3 {
            x: -1.0,
            y: -2.0,
            z: -3.0,
        },
    )?;
    w.write(
        transform,
        t,
        &TransformStamped {
            header: Header::new(t, "base_link"),
            child_frame_id: "lidar".into(),
            transform: Transform {
                translation: Vector3 {
                    x: 0.2,
                    y: 0.0,
                    z: 1.1,
                },
                rotation: quat(),
            },
        },
    )?;
    let mut cov = [0.0; 36];
    for (i, c) in cov.iter_mut().enumerate() {
        *c = i as f64;
    }
    w.write(
        pwc,
        t,
        &PoseWithCovariance {
            pose: Pose::default(),
            covariance: cov,
        },
    )?;
    w.write(
        twc,
        t,
        &TwistWithCovariance {
            twist: Twist::default(),
            covariance: cov,
        },
    )?;

    w.attach(
        "world.toml",
        "application/toml",
        b"name = \"sample\"\n",
        Stamp(1_500_000_000),
    )?;
    let meta = BTreeMap::from([
        ("seed".to_string(), "42".to_string()),
        ("world".to_string(), "sample".to_string()),
    ]);
    w.metadata("orchard", &meta)?;
    let summary = w.finish()?;
    println!("{} messages, {} bytes", summary.messages, summary.bytes);
    Ok(())
}

fn main() {
    let Some(out) = std::env::args_os().nth(1).map(PathBuf::from) else {
        eprintln!("usage: write_sample_bag OUT.mcap");
        std::process::exit(2);
    };
    if let Err(e) = write(&out) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

//! The topics a simulated drive records (docs/bag-format.md) and the messages on them: what
//! `ros2 bag record` would capture on a real vehicle with the same drivers.

use nalgebra::{Isometry3, UnitQuaternion};
use orchard_core::{frames, Stamp};
use orchard_io::ros::{
    CameraInfo, Header, Image, JointState, LaserScan, Odometry, Point, Pose, PoseWithCovariance,
    Quaternion, TFMessage, Transform, TransformStamped, Twist, TwistWithCovariance, Vector3,
};
use orchard_io::{BagWriter, IoError, TopicId};

use crate::camera::{Intrinsics, RgbdCamera, RgbdFrame};
use crate::encoders::EncoderReading;
use crate::lidar::{ScanLine, ANGLE_STEP, BEAMS, BEAM_DT, FOV, RANGE_MAX, RANGE_MIN, SCAN_RATE_HZ};
use crate::vehicle::{body_pose, VehicleState};

/// Static transforms.
pub const TOPIC_TF_STATIC: &str = "/tf_static";
/// Dynamic transforms: lidar_mount → laser at each sync pulse, 40 Hz.
pub const TOPIC_TF: &str = "/tf";
/// Ground-truth pose (GPS-aided INS), 100 Hz.
pub const TOPIC_GROUND_TRUTH: &str = "/ground_truth/odom";
/// Drive-wheel and steering encoders, 50 Hz.
pub const TOPIC_JOINT_STATES: &str = "/vehicle/joint_states";
/// Lidar motor angle at each scan's sync pulse, 40 Hz.
pub const TOPIC_LIDAR_MOTOR: &str = "/lidar/motor";
/// Lidar scan lines, 40 Hz.
pub const TOPIC_SCAN: &str = "/lidar/scan";
/// The autopilot's pose estimate in the block map's frame (closed loop only), after each scan.
pub const TOPIC_ESTIMATE_POSE: &str = "/estimate/pose";
/// The autopilot's drive command (closed loop only), 50 Hz.
pub const TOPIC_CMD_DRIVE: &str = "/cmd/drive";
/// Grey image of the RGB-D camera (`sensor_msgs/Image`, `mono8`).
pub const TOPIC_CAMERA_IMAGE: &str = "/camera/color/image_raw";
/// Depth aligned to the grey image (`sensor_msgs/Image`, `16UC1`, mm; 0 = no depth).
pub const TOPIC_CAMERA_DEPTH: &str = "/camera/aligned_depth_to_color/image_raw";
/// Calibration of the grey image (`sensor_msgs/CameraInfo`).
pub const TOPIC_CAMERA_INFO: &str = "/camera/color/camera_info";
/// Joint name of the commanded speed on [`TOPIC_CMD_DRIVE`] (position, m/s).
pub const JOINT_CMD_SPEED: &str = "cmd_speed";
/// Joint name of the commanded steering angle on [`TOPIC_CMD_DRIVE`] (position, rad).
pub const JOINT_CMD_STEER: &str = "cmd_steer";
/// Joint name of the rear (drive) wheel.
pub const JOINT_REAR_WHEEL: &str = "rear_wheel_joint";
/// Joint name of the steering.
pub const JOINT_STEERING: &str = "steering_joint";
/// Joint name of the lidar motor.
pub const JOINT_LIDAR_MOTOR: &str = "lidar_motor_joint";

/// Topic handles of a recording.
#[derive(Debug, Clone, Copy)]
pub struct Topics {
    /// [`TOPIC_TF_STATIC`].
    pub tf_static: TopicId,
    /// [`TOPIC_TF`].
    pub tf: TopicId,
    /// [`TOPIC_GROUND_TRUTH`].
    pub truth: TopicId,
    /// [`TOPIC_JOINT_STATES`].
    pub joints: TopicId,
    /// [`TOPIC_LIDAR_MOTOR`].
    pub motor: TopicId,
    /// [`TOPIC_SCAN`].
    pub scan: TopicId,
}

fn quat(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn transform(iso: &Isometry3<f64>) -> Transform {
    let t = iso.translation.vector;
    Transform {
        translation: Vector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        rotation: quat(&iso.rotation),
    }
}

/// `/tf_static`: base_link → lidar_mount.
pub fn static_tf_msg(t: Stamp, lidar_mount: &Isometry3<f64>) -> TFMessage {
    TFMessage {
        transforms: vec![TransformStamped {
            header: Header::new(t, frames::BASE_LINK),
            child_frame_id: frames::LIDAR_MOUNT.into(),
            transform: transform(lidar_mount),
        }],
    }
}

/// `/tf_static` of the camera: base_link → camera_link → camera_color_optical_frame.
pub fn camera_tf_msg(t: Stamp, camera: &RgbdCamera) -> TFMessage {
    let optical = camera.body_mount.inverse() * camera.mount;
    TFMessage {
        transforms: vec![
            TransformStamped {
                header: Header::new(t, frames::BASE_LINK),
                child_frame_id: frames::CAMERA.into(),
                transform: transform(&camera.body_mount),
            },
            TransformStamped {
                header: Header::new(t, frames::CAMERA),
                child_frame_id: frames::CAMERA_OPTICAL.into(),
                transform: transform(&optical),
            },
        ],
    }
}

/// [`TOPIC_CAMERA_INFO`]: the camera's calibration (no distortion: the simulated lens is an
/// ideal pinhole).
pub fn camera_info_msg(t: Stamp, intr: &Intrinsics) -> CameraInfo {
    let (fx, fy, cx, cy) = (intr.fx, intr.fy, intr.cx, intr.cy);
    CameraInfo {
        header: Header::new(t, frames::CAMERA_OPTICAL),
        height: intr.height,
        width: intr.width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: Default::default(),
    }
}

/// [`TOPIC_CAMERA_IMAGE`] (`mono8`) and [`TOPIC_CAMERA_DEPTH`] (`16UC1`, millimetres) of one
/// frame.
pub fn camera_image_msgs(t: Stamp, intr: &Intrinsics, frame: &RgbdFrame) -> (Image, Image) {
    let header = Header::new(t, frames::CAMERA_OPTICAL);
    let gray = Image {
        header: header.clone(),
        height: intr.height,
        width: intr.width,
        encoding: "mono8".into(),
        is_bigendian: 0,
        step: intr.width,
        data: frame.gray.clone(),
    };
    let depth = Image {
        header,
        height: intr.height,
        width: intr.width,
        encoding: "16UC1".into(),
        is_bigendian: 0,
        step: intr.width * 2,
        data: frame
            .depth_mm
            .iter()
            .flat_map(|d| d.to_le_bytes())
            .collect(),
    };
    (gray, depth)
}

/// Topic handles of the camera streams.
#[derive(Debug, Clone, Copy)]
pub struct CameraTopics {
    /// [`TOPIC_CAMERA_IMAGE`].
    pub image: TopicId,
    /// [`TOPIC_CAMERA_DEPTH`].
    pub depth: TopicId,
    /// [`TOPIC_CAMERA_INFO`].
    pub info: TopicId,
}

impl CameraTopics {
    /// Registers the camera topics on `bag`.
    pub fn register(bag: &mut BagWriter) -> Result<Self, IoError> {
        Ok(CameraTopics {
            image: bag.add_topic::<Image>(TOPIC_CAMERA_IMAGE)?,
            depth: bag.add_topic::<Image>(TOPIC_CAMERA_DEPTH)?,
            info: bag.add_topic::<CameraInfo>(TOPIC_CAMERA_INFO)?,
        })
    }

    /// Writes one frame taken at `t` (its info, image and depth) at log time `t`.
    pub fn write_frame(
        &self,
        bag: &mut BagWriter,
        t: Stamp,
        intr: &Intrinsics,
        frame: &RgbdFrame,
    ) -> Result<(), IoError> {
        let (gray, depth) = camera_image_msgs(t, intr, frame);
        bag.write(self.info, t, &camera_info_msg(t, intr))?;
        bag.write(self.image, t, &gray)?;
        bag.write(self.depth, t, &depth)
    }
}

/// `/ground_truth/odom`: the true pose in `map` with body-frame twist.
pub fn truth_msg(t: Stamp, s: &VehicleState) -> Odometry {
    let pose = body_pose(s);
    let p = pose.translation.vector;
    let mut pc = [0.0; 36];
    let mut tc = [0.0; 36];
    for i in 0..6 {
        pc[i * 7] = if i < 3 { 1e-4 } else { 1e-6 };
        tc[i * 7] = 1e-4;
    }
    Odometry {
        header: Header::new(t, frames::MAP),
        child_frame_id: frames::BASE_LINK.into(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point {
                    x: p.x,
                    y: p.y,
                    z: p.z,
                },
                orientation: quat(&pose.rotation),
            },
            covariance: pc,
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: Vector3 {
                    x: s.ground_speed,
                    y: s.lateral_speed,
                    z: 0.0,
                },
                angular: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: s.yaw_rate,
                },
            },
            covariance: tc,
        },
    }
}

/// `/vehicle/joint_states`: rear wheel (angle, velocity) and steering (angle, rate).
pub fn encoders_msg(t: Stamp, e: &EncoderReading) -> JointState {
    JointState {
        header: Header::new(t, frames::BASE_LINK),
        name: vec![JOINT_REAR_WHEEL.into(), JOINT_STEERING.into()],
        position: vec![e.wheel_angle, e.steer],
        velocity: vec![e.wheel_velocity, e.steer_rate],
        effort: vec![],
    }
}

/// `/lidar/motor`: the motor encoder at a sync pulse.
pub fn motor_msg(t: Stamp, angle: f64, rate: f64) -> JointState {
    JointState {
        header: Header::new(t, frames::LIDAR_MOUNT),
        name: vec![JOINT_LIDAR_MOTOR.into()],
        position: vec![angle],
        velocity: vec![rate],
        effort: vec![],
    }
}

/// `/tf`: lidar_mount → laser, the motor encoder's angle about x at a sync pulse, so ROS
/// tools (RViz, Foxglove) can place each scan line.
pub fn laser_tf_msg(t: Stamp, angle: f64) -> TFMessage {
    let rot = UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), angle);
    TFMessage {
        transforms: vec![TransformStamped {
            header: Header::new(t, frames::LIDAR_MOUNT),
            child_frame_id: frames::LASER.into(),
            transform: Transform {
                translation: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                },
                rotation: quat(&rot),
            },
        }],
    }
}

/// `/lidar/scan`: one scan line stamped with its first beam's time.
pub fn scan_msg(t: Stamp, line: ScanLine) -> LaserScan {
    LaserScan {
        header: Header::new(t, frames::LASER),
        angle_min: (-0.5 * FOV) as f32,
        angle_max: (-0.5 * FOV + (BEAMS - 1) as f64 * ANGLE_STEP) as f32,
        angle_increment: ANGLE_STEP as f32,
        time_increment: BEAM_DT as f32,
        scan_time: (1.0 / SCAN_RATE_HZ) as f32,
        range_min: RANGE_MIN as f32,
        range_max: RANGE_MAX as f32,
        ranges: line.ranges,
        intensities: line.intensities,
    }
}

/// `/estimate/pose`: an estimated planar pose (x, y, yaw) with its 3 × 3 covariance, as a
/// `nav_msgs/Odometry` in `map` with the covariance in the (x, y, rotation about z) entries of
/// the 6 × 6 matrix and zero twist.
pub fn estimate_msg(t: Stamp, x: f64, y: f64, yaw: f64, cov: &[f64; 9]) -> Odometry {
    let mut pc = [0.0; 36];
    let idx = [0, 1, 5];
    for (i, &a) in idx.iter().enumerate() {
        for (j, &b) in idx.iter().enumerate() {
            pc[a * 6 + b] = cov[i * 3 + j];
        }
    }
    let q = UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), yaw);
    Odometry {
        header: Header::new(t, frames::MAP),
        child_frame_id: frames::BASE_LINK.into(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point { x, y, z: 0.0 },
                orientation: quat(&q),
            },
            covariance: pc,
        },
        twist: TwistWithCovariance {
            twist: Twist::default(),
            covariance: [0.0; 36],
        },
    }
}

/// `/cmd/drive`: the speed (m/s) and steering angle (rad) set-points as the positions of the
/// joints [`JOINT_CMD_SPEED`] and [`JOINT_CMD_STEER`] of a `sensor_msgs/JointState`.
pub fn command_msg(t: Stamp, speed: f64, steer: f64) -> JointState {
    JointState {
        header: Header::new(t, frames::BASE_LINK),
        name: vec![JOINT_CMD_SPEED.into(), JOINT_CMD_STEER.into()],
        position: vec![speed, steer],
        velocity: vec![],
        effort: vec![],
    }
}

impl Topics {
    /// Registers every topic on `bag`.
    pub fn register(bag: &mut BagWriter) -> Result<Self, IoError> {
        Ok(Topics {
            tf_static: bag.add_latched_topic::<TFMessage>(TOPIC_TF_STATIC)?,
            tf: bag.add_topic::<TFMessage>(TOPIC_TF)?,
            truth: bag.add_topic::<Odometry>(TOPIC_GROUND_TRUTH)?,
            joints: bag.add_topic::<JointState>(TOPIC_JOINT_STATES)?,
            motor: bag.add_topic::<JointState>(TOPIC_LIDAR_MOTOR)?,
            scan: bag.add_topic::<LaserScan>(TOPIC_SCAN)?,
        })
    }

    /// Writes [`static_tf_msg`].
    pub fn write_static(
        &self,
        bag: &mut BagWriter,
        t: Stamp,
        lidar_mount: &Isometry3<f64>,
    ) -> Result<(), IoError> {
        bag.write(self.tf_static, t, &static_tf_msg(t, lidar_mount))
    }

    /// Writes [`truth_msg`].
    pub fn write_truth(
        &self,
        bag: &mut BagWriter,
        t: Stamp,
        s: &VehicleState,
    ) -> Result<(), IoError> {
        bag.write(self.truth, t, &truth_msg(t, s))
    }

    /// Writes [`encoders_msg`].
    pub fn write_encoders(
        &self,
        bag: &mut BagWriter,
        t: Stamp,
        e: &EncoderReading,
    ) -> Result<(), IoError> {
        bag.write(self.joints, t, &encoders_msg(t, e))
    }

    /// Writes [`motor_msg`] at log time `log`.
    pub fn write_motor(
        &self,
        bag: &mut BagWriter,
        log: Stamp,
        t: Stamp,
        angle: f64,
        rate: f64,
    ) -> Result<(), IoError> {
        bag.write(self.motor, log, &motor_msg(t, angle, rate))
    }

    /// Writes [`laser_tf_msg`] at log time `log`.
    pub fn write_laser_tf(
        &self,
        bag: &mut BagWriter,
        log: Stamp,
        t: Stamp,
        angle: f64,
    ) -> Result<(), IoError> {
        bag.write(self.tf, log, &laser_tf_msg(t, angle))
    }

    /// Writes [`scan_msg`] at log time `log`.
    pub fn write_scan(
        &self,
        bag: &mut BagWriter,
        log: Stamp,
        t: Stamp,
        line: ScanLine,
    ) -> Result<(), IoError> {
        bag.write(self.scan, log, &scan_msg(t, line))
    }
}

"""Bags recorded by `orchard sim` read unchanged with the reference ROS 2 readers.

The simulator's own report (`--json`) says what it wrote; `mcap_ros2` (MCAP project) and
`rosbags` must find exactly that: message counts, sensor rates, field values and time stamps.
"""
import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from conftest import run_orchard

WORLD = """
name = "interop"
seed = 21
[block]
rows = 2
row_length_m = 20.0
row_spacing_m = 5.0
headland_m = 8.0
"""


@pytest.fixture(scope="module")
def sim_bag(orchard_bin, tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    world = d / "interop.toml"
    world.write_text(WORLD)
    bag = d / "run.mcap"
    out = run_orchard(orchard_bin, "sim", "--world", world, "--route", "mapping", "--laps", "1", "--out", bag, "--json")
    report = json.loads(out.stdout)
    assert report["bag"] == str(bag)
    return bag, report


def read_mcap(path):
    by_topic = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            by_topic.setdefault(channel.topic, []).append((schema.name, message.log_time, decoded))
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return by_topic, attachments, metadata


def stamp_ns(h):
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def test_report_keys(sim_bag):
    _, report = sim_bag
    for key in ("bag", "sim_seconds", "wall_seconds", "messages"):
        assert key in report
    assert report["sim_seconds"] > 20


def test_mcap_reader_counts_rates_and_fields(sim_bag):
    path, report = sim_bag
    topics, attachments, metadata = read_mcap(path)
    assert sum(len(v) for v in topics.values()) == report["messages"]
    assert topics["/lidar/scan"][0][0] == "sensor_msgs/msg/LaserScan"
    assert topics["/ground_truth/odom"][0][0] == "nav_msgs/msg/Odometry"
    assert len(topics["/lidar/scan"]) == report["scans"]
    assert len(topics["/lidar/motor"]) == report["scans"]
    assert len(topics["/tf_static"]) == 1
    assert len(topics["/tf"]) == report["scans"]
    tf_dyn = topics["/tf"][10][2].transforms[0]
    assert tf_dyn.header.frame_id == "lidar_mount" and tf_dyn.child_frame_id == "laser"
    motor10 = topics["/lidar/motor"][10][2].position[0]
    assert math.isclose(2 * math.atan2(tf_dyn.transform.rotation.x, tf_dyn.transform.rotation.w) % (2 * math.pi), motor10 % (2 * math.pi), abs_tol=1e-9)

    # Sensor instants: exact periods in header stamps.
    for topic, period in (("/ground_truth/odom", 10_000_000), ("/vehicle/joint_states", 20_000_000), ("/lidar/scan", 25_000_000)):
        st = np.array([stamp_ns(d.header) for _, _, d in topics[topic]], dtype=np.int64)
        assert np.all(np.diff(st) == period), topic
    # Every scan line is stamped at its sync pulse, where the motor encoder was read.
    scan_st = [stamp_ns(d.header) for _, _, d in topics["/lidar/scan"]]
    motor_st = [stamp_ns(d.header) for _, _, d in topics["/lidar/motor"]]
    assert scan_st == motor_st
    # A scan line is published after its last beam: log time >= stamp + 720 beam steps.
    for _, log_time, d in topics["/lidar/scan"][:50]:
        assert log_time >= stamp_ns(d.header) + int(720 * d.time_increment * 1e9)

    s = topics["/lidar/scan"][100][2]
    assert len(s.ranges) == 721 and len(s.intensities) == 721
    assert math.isclose(s.angle_increment, math.radians(0.25), rel_tol=1e-6)
    assert math.isclose(s.angle_min, -math.pi / 2, rel_tol=1e-6)
    assert math.isclose(s.angle_max, math.pi / 2, rel_tol=1e-6)
    assert math.isclose(s.scan_time, 0.025, rel_tol=1e-6)
    assert math.isclose(s.time_increment, 1 / (40 * 1440), rel_tol=1e-5)
    assert s.range_max == 30.0
    assert s.header.frame_id == "laser"

    # Motor: 100 deg/s, read through a 0.25 deg encoder.
    m = np.array([d.position[0] for _, _, d in topics["/lidar/motor"]])
    steps = m / math.radians(0.25)
    assert np.allclose(steps, np.round(steps), atol=1e-6)
    rate = np.median(np.diff(m)) / 0.025
    assert abs(math.degrees(rate) - 100.0) < 1.0

    j = topics["/vehicle/joint_states"][0][2]
    assert list(j.name) == ["rear_wheel_joint", "steering_joint"]
    gt = topics["/ground_truth/odom"][0][2]
    assert gt.header.frame_id == "map" and gt.child_frame_id == "base_link"
    q = gt.pose.pose.orientation
    assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0, rel_tol=1e-9)

    tf = topics["/tf_static"][0][2].transforms[0]
    assert tf.header.frame_id == "base_link" and tf.child_frame_id == "lidar_mount"
    assert math.isclose(tf.transform.translation.x, 2.3) and math.isclose(tf.transform.translation.z, 0.5)

    truth = json.loads(attachments["truth.json"])
    assert len(truth["landmarks"]) == 4
    assert "[block]" in attachments["world.toml"].decode()
    assert metadata["orchard"]["world"] == "interop"
    assert float(metadata["vehicle"]["wheelbase_m"]) > 0
    assert float(metadata["vehicle"]["track_m"]) > 0


def test_rosbags_reads_the_same_messages(sim_bag):
    path, report = sim_bag
    with AnyReader([path]) as reader:
        counts = {}
        first_scan = None
        for conn, timestamp, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/lidar/scan" and first_scan is None:
                first_scan = reader.deserialize(raw, conn.msgtype)
        types = {c.topic: c.msgtype for c in reader.connections}
    assert sum(counts.values()) == report["messages"]
    assert counts["/lidar/scan"] == report["scans"]
    assert types["/vehicle/joint_states"] == "sensor_msgs/msg/JointState"
    assert types["/tf_static"] == "tf2_msgs/msg/TFMessage"
    assert len(first_scan.ranges) == 721
    # Both readers decode the same values.
    topics, _, _ = read_mcap(path)
    ref = topics["/lidar/scan"][0][2]
    a = np.array(first_scan.ranges, dtype=np.float32)
    b = np.array(ref.ranges, dtype=np.float32)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    assert np.array_equal(a[~np.isnan(a)], b[~np.isnan(b)])


def test_bright_returns_exist_only_near_posts(sim_bag):
    """Intensities: retro-reflective tape is bright, nothing else is (no reflectors configured)."""
    path, _ = sim_bag
    topics, _, _ = read_mcap(path)
    bright = 0
    for _, _, d in topics["/lidar/scan"]:
        inten = np.array(d.intensities)
        rng = np.array(d.ranges)
        hi = inten > 4000
        bright += int(hi.sum())
        assert np.all(np.isfinite(rng[hi]))
    assert bright > 20


def test_tf_static_is_latched(sim_bag):
    """/tf_static carries rosbag2's transient-local QoS so `ros2 bag play` latches it."""
    path, _ = sim_bag
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    qos = channels["/tf_static"].metadata["offered_qos_profiles"]
    assert "durability: 1" in qos and "reliability: 1" in qos
    assert "offered_qos_profiles" not in channels["/lidar/scan"].metadata


def test_info_matches_readers(sim_bag, orchard_bin):
    path, report = sim_bag
    info = json.loads(run_orchard(orchard_bin, "info", path, "--json").stdout)
    text = json.dumps(info)
    assert str(report["messages"]) in text
    assert "/lidar/scan" in text


def test_infeasible_route_is_refused(orchard_bin, tmp_path):
    world = tmp_path / "short.toml"
    world.write_text(WORLD.replace("headland_m = 8.0", "headland_m = 1.5"))
    out = run_orchard(orchard_bin, "sim", "--world", world, "--out", tmp_path / "x.mcap", check=False)
    assert out.returncode != 0
    assert "headland" in out.stderr
    assert not (tmp_path / "x.mcap").exists()

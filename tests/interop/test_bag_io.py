"""Bags written by orchard-io are read correctly by the reference ROS 2 bag readers.

A small Rust example writes one bag holding every supported message type with known values;
`mcap_ros2` (the MCAP project's ROS 2 decoder) and `rosbags` must both read it, and must agree
with what the example wrote. `orchard info --json` must report the same counts.
"""
import json
import pathlib
import subprocess

import numpy as np
import pytest

from conftest import REPO, run_orchard

T0 = 1_500_000_000  # ns; the example writes three 100 Hz samples from here, singles at T0 + 30 ms
DT = 10_000_000

EXPECTED_TOPICS = {
    "/scan": ("sensor_msgs/msg/LaserScan", 3),
    "/joint_states": ("sensor_msgs/msg/JointState", 3),
    "/odom": ("nav_msgs/msg/Odometry", 3),
    "/tf": ("tf2_msgs/msg/TFMessage", 3),
    "/pose": ("geometry_msgs/msg/PoseStamped", 3),
    "/text": ("std_msgs/msg/String", 1),
    "/cmd_vel": ("geometry_msgs/msg/Twist", 1),
    "/point": ("geometry_msgs/msg/Point", 1),
    "/header": ("std_msgs/msg/Header", 1),
    "/time": ("builtin_interfaces/msg/Time", 1),
    "/vector": ("geometry_msgs/msg/Vector3", 1),
    "/transform": ("geometry_msgs/msg/TransformStamped", 1),
    "/pose_cov": ("geometry_msgs/msg/PoseWithCovariance", 1),
    "/twist_cov": ("geometry_msgs/msg/TwistWithCovariance", 1),
}


def write_sample(out: pathlib.Path) -> pathlib.Path:
    subprocess.run(
        ["cargo", "run", "-q", "-p", "orchard-io", "--example", "write_sample_bag", "--", str(out)],
        cwd=REPO,
        check=True,
        capture_output=True,
        text=True,
    )
    return out


@pytest.fixture(scope="module")
def sample_bag(tmp_path_factory) -> pathlib.Path:
    return write_sample(tmp_path_factory.mktemp("bag") / "sample.mcap")


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def check_messages(by_topic):
    """Checks decoded messages (topic -> list of (log_time_ns, msg)) against the example's values.

    Works for both readers: they expose the same field names."""
    assert {t: len(v) for t, v in by_topic.items()} == {t: n for t, (_, n) in EXPECTED_TOPICS.items()}

    for i, (t, scan) in enumerate(by_topic["/scan"]):
        assert t == T0 + i * DT
        assert stamp_ns(scan.header.stamp) == t
        assert scan.header.frame_id == "laser"
        assert scan.angle_min == -1.5 and scan.angle_max == 1.5 and scan.angle_increment == 0.75
        assert scan.range_max == 30.0
        assert scan.scan_time == pytest.approx(0.1, rel=1e-6)
        np.testing.assert_array_equal(np.asarray(scan.ranges, dtype=np.float32), [1.0 + i, 2, 3, 4, 5])
        assert len(scan.intensities) == 0

    for i, (t, js) in enumerate(by_topic["/joint_states"]):
        assert stamp_ns(js.header.stamp) == t
        assert list(js.name) == ["left_wheel", "right_wheel"]
        np.testing.assert_allclose(js.position, [0.1 * i, 0.2 * i])
        np.testing.assert_array_equal(js.velocity, [1.0, 1.5])
        assert len(js.effort) == 0

    for i, (t, odom) in enumerate(by_topic["/odom"]):
        assert stamp_ns(odom.header.stamp) == t
        assert odom.header.frame_id == "odom" and odom.child_frame_id == "base_link"
        p = odom.pose.pose.position
        assert (p.x, p.y, p.z) == (i, 2.0 * i, 0.0)
        q = odom.pose.pose.orientation
        assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.6, 0.8)
        cov = np.asarray(odom.pose.covariance)
        assert cov.shape == (36,)
        assert (cov[0], cov[7], cov[35]) == (0.01, 0.02, 0.05)
        assert np.count_nonzero(cov) == 3
        assert odom.twist.twist.linear.x == 1.0 and odom.twist.twist.angular.z == 0.25
        assert np.asarray(odom.twist.covariance)[0] == 0.1

    for i, (t, tf) in enumerate(by_topic["/tf"]):
        assert len(tf.transforms) == 2
        a, b = tf.transforms
        assert (a.header.frame_id, a.child_frame_id) == ("map", "odom")
        assert (b.header.frame_id, b.child_frame_id) == ("odom", "base_link")
        assert stamp_ns(a.header.stamp) == t
        assert (a.transform.translation.x, a.transform.translation.y) == (i, -i)
        assert b.transform.translation.z == 0.5
        assert b.transform.rotation.w == 0.8

    for i, (t, ps) in enumerate(by_topic["/pose"]):
        assert ps.header.frame_id == "map"
        assert (ps.pose.position.x, ps.pose.position.y, ps.pose.position.z) == (3.0, 4.0, i)
        assert ps.pose.orientation.w == 1.0

    t3 = T0 + 3 * DT
    single = {topic: msgs[0] for topic, msgs in by_topic.items() if len(msgs) == 1}
    assert all(t == t3 for t, _ in single.values())
    assert single["/text"][1].data == "orchard ünïcode"
    tw = single["/cmd_vel"][1]
    assert (tw.linear.x, tw.angular.z) == (0.5, -0.3)
    pt = single["/point"][1]
    assert (pt.x, pt.y, pt.z) == (1.0, 2.0, 3.0)
    hd = single["/header"][1]
    assert stamp_ns(hd.stamp) == t3 and hd.frame_id == "a"
    tm = single["/time"][1]
    assert (tm.sec, tm.nanosec) == (7, 8)
    v = single["/vector"][1]
    assert (v.x, v.y, v.z) == (-1.0, -2.0, -3.0)
    ts = single["/transform"][1]
    assert (ts.header.frame_id, ts.child_frame_id) == ("base_link", "lidar")
    assert ts.transform.translation.z == 1.1
    for topic in ("/pose_cov", "/twist_cov"):
        np.testing.assert_array_equal(np.asarray(single[topic][1].covariance), np.arange(36.0))
    assert single["/pose_cov"][1].pose.orientation.w == 1.0


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # read_ros2_messages is the documented entry point
def test_mcap_ros2_reads_every_type(sample_bag):
    from mcap.reader import make_reader
    from mcap_ros2.reader import read_ros2_messages

    with open(sample_bag, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        assert header.profile == "ros2"
        assert header.library == "orchard-io"
        summary = reader.get_summary()
        assert summary.statistics.message_count == 24
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        attachments = list(reader.iter_attachments())
        assert [(a.name, a.media_type, a.data) for a in attachments] == [
            ("world.toml", "application/toml", b'name = "sample"\n')
        ]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata == {"orchard": {"seed": "42", "world": "sample"}}

    by_topic = {}
    for m in read_ros2_messages(str(sample_bag)):
        assert m.log_time_ns == m.publish_time_ns
        assert m.schema.name == EXPECTED_TOPICS[m.channel.topic][0]
        by_topic.setdefault(m.channel.topic, []).append((m.log_time_ns, m.ros_msg))
    check_messages(by_topic)


def test_rosbags_reads_every_type(sample_bag):
    from rosbags.highlevel import AnyReader

    by_topic = {}
    with AnyReader([sample_bag]) as reader:
        types = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert types == EXPECTED_TOPICS
        assert reader.start_time == T0
        assert reader.end_time == T0 + 3 * DT + 1  # rosbags reports an exclusive end
        for conn, t, raw in reader.messages():
            by_topic.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    check_messages(by_topic)


def test_same_input_gives_identical_bytes(sample_bag, tmp_path):
    again = write_sample(tmp_path / "again.mcap")
    assert again.read_bytes() == sample_bag.read_bytes()
    assert not list(tmp_path.glob(".*partial")), "temporary file left behind"


def test_orchard_info_json(orchard_bin, sample_bag):
    out = run_orchard(orchard_bin, "info", sample_bag, "--json").stdout
    info = json.loads(out)
    assert info["messages"] == 24
    assert info["bytes"] == sample_bag.stat().st_size
    assert info["start_ns"] == T0 and info["end_ns"] == T0 + 3 * DT
    assert info["duration_s"] == pytest.approx(0.03)
    topics = {t["topic"]: t for t in info["topics"]}
    assert {k: (t["type"], t["count"]) for k, t in topics.items()} == EXPECTED_TOPICS
    assert {t["serialization_format"] for t in topics.values()} == {"cdr"}
    assert topics["/scan"]["rate_hz"] == pytest.approx(100.0)

    text = run_orchard(orchard_bin, "info", sample_bag).stdout
    assert "Messages:          24" in text
    assert "Topic: /scan" in text and "sensor_msgs/msg/LaserScan" in text and "Count: 3" in text

    missing = run_orchard(orchard_bin, "info", sample_bag.parent / "nope.mcap", check=False)
    assert missing.returncode != 0 and "nope.mcap" in missing.stderr

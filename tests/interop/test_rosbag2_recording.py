"""A recording made the way `ros2 bag record` makes one maps like the simulator's own bag.

rosbags (a ROS 2 bag library nobody on this project wrote) records the simulator's messages
again into a rosbag2 folder with MCAP storage: its own CDR serialiser and message definitions,
a robot's own topic and joint names, a static transform tree with more in it than the lidar
(an IMU, a camera, the lidar on a mast), and none of the simulator's metadata records,
attachments or ground truth. Told the names and the vehicle constants, `orchard map` must map
it as it maps the original.
"""
import dataclasses
import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from conftest import run_orchard

WORLD = """
name = "recorded"
seed = 5
[block]
rows = 3
row_length_m = 24.0
row_spacing_m = 5.0
headland_m = 8.0
"""

TOPICS = {
    "/lidar/scan": "/robot/front_lidar/scan",
    "/lidar/motor": "/robot/front_lidar/motor_state",
    "/vehicle/joint_states": "/robot/joint_states",
    "/tf_static": "/tf_static",
}
JOINTS = {"rear_wheel_joint": "wheel_rear_left_joint", "steering_joint": "front_steer_joint"}


def vehicle_metadata(path):
    with open(path, "rb") as f:
        for m in make_reader(f).iter_metadata():
            if m.name == "vehicle":
                return dict(m.metadata)
    raise AssertionError("the simulator's bag has a vehicle record")


def transform(store, parent, child, xyz, quat, stamp):
    tf = store.types
    return tf["geometry_msgs/msg/TransformStamped"](
        header=tf["std_msgs/msg/Header"](stamp=stamp, frame_id=parent),
        child_frame_id=child,
        transform=tf["geometry_msgs/msg/Transform"](
            translation=tf["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
            rotation=tf["geometry_msgs/msg/Quaternion"](x=quat[0], y=quat[1], z=quat[2], w=quat[3]),
        ),
    )


def quat_mul(a, b):
    (ax, ay, az, aw), (bx, by, bz, bw) = a, b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def rotate(q, v):
    x, y, z, _ = quat_mul(quat_mul(q, (*v, 0.0)), (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


def rerecord(src, dst, store):
    """Writes the messages of the topics in TOPICS from `src` to the rosbag2 folder `dst`."""
    with AnyReader([src]) as reader, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = [c for c in reader.connections if c.topic in TOPICS]
        out = {c.topic: writer.add_connection(TOPICS[c.topic], c.msgtype, typestore=store) for c in conns}
        for conn, t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype == "sensor_msgs/msg/JointState":
                msg = dataclasses.replace(msg, name=[JOINTS.get(n, n) for n in msg.name])
            if conn.topic == "/tf_static":
                # The lidar on a mast: base_link -> mast_link (turned 30° about z) -> lidar_mount,
                # after an IMU and a camera.
                (mount,) = msg.transforms
                tr, r = mount.transform.translation, mount.transform.rotation
                q_mast = (0.0, 0.0, math.sin(math.radians(15)), math.cos(math.radians(15)))
                t_mast = (0.4, -0.1, 0.5)
                q_inv = (-q_mast[0], -q_mast[1], -q_mast[2], q_mast[3])
                rest = rotate(q_inv, (tr.x - t_mast[0], tr.y - t_mast[1], tr.z - t_mast[2]))
                q_rest = quat_mul(q_inv, (r.x, r.y, r.z, r.w))
                stamp = mount.header.stamp
                msg = dataclasses.replace(
                    msg,
                    transforms=[
                        transform(store, "base_link", "imu_link", (0.1, 0.0, 0.2), (0.0, 0.0, 0.0, 1.0), stamp),
                        transform(store, "base_link", "camera_link", (1.5, 0.0, 1.1), (0.0, 0.0, 0.0, 1.0), stamp),
                        transform(store, "mast_link", mount.child_frame_id, rest, q_rest, stamp),
                        transform(store, "base_link", "mast_link", t_mast, q_mast, stamp),
                    ],
                )
            writer.write(out[conn.topic], t, store.serialize_cdr(msg, conn.msgtype))


@pytest.fixture(scope="module")
def recordings(orchard_bin, tmp_path_factory):
    d = tmp_path_factory.mktemp("rosbag2")
    world = d / "recorded.toml"
    world.write_text(WORLD)
    sim = d / "sim.mcap"
    run_orchard(orchard_bin, "sim", "--world", world, "--laps", "2", "--out", sim)
    folder = d / "recorded"
    rerecord(sim, folder, get_typestore(Stores.ROS2_HUMBLE))
    (recorded,) = folder.glob("*.mcap")
    return sim, recorded


def names_args():
    return [
        "--scan-topic", TOPICS["/lidar/scan"],
        "--motor-topic", TOPICS["/lidar/motor"],
        "--joints-topic", TOPICS["/vehicle/joint_states"],
        "--wheel-joint", JOINTS["rear_wheel_joint"],
        "--steer-joint", JOINTS["steering_joint"],
    ]


def test_the_recording_is_a_rosbag2_folder_without_the_simulator_s_extras(recordings):
    _, recorded = recordings
    assert (recorded.parent / "metadata.yaml").is_file()
    with open(recorded, "rb") as f:
        reader = make_reader(f)
        assert not list(reader.iter_attachments())
        assert not [m for m in reader.iter_metadata() if m.name == "vehicle"]
        topics = {c.topic for c in reader.get_summary().channels.values()}
    assert topics == set(TOPICS.values())


@pytest.mark.parametrize("method", ["graph", "paper"])
def test_orchard_maps_the_recording_as_the_original(orchard_bin, recordings, tmp_path, method):
    sim, recorded = recordings
    v = vehicle_metadata(sim)
    original, again = tmp_path / "sim.map.json", tmp_path / "recorded.map.json"
    run_orchard(orchard_bin, "map", sim, "--method", method, "--out", original)
    run_orchard(
        orchard_bin, "map", recorded, "--method", method, "--out", again, *names_args(),
        "--wheelbase-m", v["wheelbase_m"], "--wheel-radius-m", v["wheel_radius_m"], "--track-m", v["track_m"],
    )
    a, b = json.loads(original.read_text()), json.loads(again.read_text())
    assert len(a["landmarks"]) >= 6, a["warnings"]
    assert len(b["landmarks"]) == len(a["landmarks"]), b["warnings"]
    pa = np.array([l["position_m"] for l in a["landmarks"]])
    pb = np.array([l["position_m"] for l in b["landmarks"]])
    # The mast splits the mount into two transforms: the same to rounding.
    assert np.abs(pa - pb).max() < 1e-6
    assert [(r["start_landmark"], r["end_landmark"]) for r in a["rows"]] == [
        (r["start_landmark"], r["end_landmark"]) for r in b["rows"]
    ]


def test_a_recording_without_the_vehicle_constants_is_refused_with_the_option_to_give(orchard_bin, recordings, tmp_path):
    _, recorded = recordings
    out = run_orchard(orchard_bin, "map", recorded, "--out", tmp_path / "m.json", *names_args(), check=False)
    assert out.returncode != 0
    assert "--wheelbase-m" in out.stderr and recorded.name in out.stderr, out.stderr
    assert not (tmp_path / "m.json").exists()

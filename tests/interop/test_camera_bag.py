"""The RGB-D camera streams of `orchard sim --camera` read with the reference ROS 2 readers,
their geometry checked against the bag's own ground truth, and `orchard vo` on them evaluated
with evo.

`rosbags` and `mcap_ros2` must decode the images and the calibration; the depth pixels,
back-projected with the bag's `CameraInfo`, chained through its `/tf_static` and the true
vehicle pose, must land on the ground under the vehicle and on the trunks of `truth.json`.
The visual odometry's trajectory, read by evo's TUM reader and compared by `evo_ape` / `evo_rpe`
with the ground truth as rosbags decodes it, must follow the drive and give the APE and RPE
that `orchard vo` reports.
"""
import copy
import json

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from evo.core import metrics, sync
from evo.core.trajectory import PoseTrajectory3D
from evo.main_ape import ape as evo_ape
from evo.main_rpe import rpe as evo_rpe
from evo.tools import file_interface
from rosbags.highlevel import AnyReader

from conftest import run_orchard

RATE_HZ = 5.0
IMAGE = "/camera/color/image_raw"
DEPTH = "/camera/aligned_depth_to_color/image_raw"
INFO = "/camera/color/camera_info"


@pytest.fixture(scope="module")
def camera_bag(orchard_bin, tmp_path_factory):
    bag = tmp_path_factory.mktemp("camera") / "plot.mcap"
    # Two laps, so the back end has a place to recognise.
    out = run_orchard(orchard_bin, "sim", "--world", "plot", "--laps", "2", "--speed", "0.5",
                      "--camera", "--camera-rate", RATE_HZ, "--out", bag, "--json")
    return bag, json.loads(out.stdout)


def stamp_ns(h):
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def quat_matrix(q):
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def iso(rotation, translation):
    m = np.eye(4)
    m[:3, :3] = quat_matrix(rotation)
    m[:3, 3] = [translation.x, translation.y, translation.z]
    return m


def read_all(bag):
    with AnyReader([bag]) as r:
        by_topic = {}
        for con, _, raw in r.messages():
            by_topic.setdefault(con.topic, []).append(r.deserialize(raw, con.msgtype))
        attachments = {}
    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    return by_topic, json.loads(attachments["truth.json"])


@pytest.fixture(scope="module")
def camera_data(camera_bag):
    bag, report = camera_bag
    topics, truth = read_all(bag)
    return report, topics, truth


def test_both_readers_decode_the_camera_streams(camera_bag, camera_data):
    bag, report = camera_bag
    _, topics, _ = camera_data
    n = report["camera_frames"]
    assert n >= 0.9 * RATE_HZ * report["sim_seconds"]
    for topic in (IMAGE, DEPTH, INFO):
        assert len(topics[topic]) == n, topic
    counts = {}
    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _, decoded in reader.iter_decoded_messages(topics=[IMAGE, DEPTH, INFO]):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == DEPTH:
                assert schema.name == "sensor_msgs/msg/Image"
                assert decoded.encoding == "16UC1" and decoded.step == 2 * decoded.width
    assert counts == {IMAGE: n, DEPTH: n, INFO: n}
    img, dep, info = topics[IMAGE][0], topics[DEPTH][0], topics[INFO][0]
    assert (img.encoding, img.width, img.height, img.step) == ("mono8", 424, 240, 424)
    assert len(img.data) == img.step * img.height and len(dep.data) == dep.step * dep.height
    assert img.header.frame_id == dep.header.frame_id == info.header.frame_id == "camera_color_optical_frame"
    # Table A4's colour K (1280 x 720) scaled to 424 x 240.
    k = np.array(info.k).reshape(3, 3)
    assert k[0, 0] == pytest.approx(588.422 * 424 / 1280, rel=1e-9)
    assert k[1, 1] == pytest.approx(587.639 * 240 / 720, rel=1e-9)
    stamps = np.array([stamp_ns(m.header) for m in topics[IMAGE]])
    assert np.all(stamps == np.array([stamp_ns(m.header) for m in topics[DEPTH]]))
    period = np.diff(stamps) * 1e-9
    assert np.all(np.abs(period - 1.0 / RATE_HZ) <= 1e-3)


def camera_in_body(topics):
    frames = {}
    for msg in topics["/tf_static"]:
        for t in msg.transforms:
            frames[(t.header.frame_id, t.child_frame_id)] = iso(t.transform.rotation, t.transform.translation)
    return frames[("base_link", "camera_link")] @ frames[("camera_link", "camera_color_optical_frame")]


def world_points(topics, index, body_in_cam):
    """World points (N x 3) of frame `index`'s valid depth pixels and the base_link z."""
    info = topics[INFO][index]
    dep = topics[DEPTH][index]
    k = np.array(info.k).reshape(3, 3)
    depth = np.frombuffer(bytes(dep.data), dtype="<u2").reshape(dep.height, dep.width) * 1e-3
    v, u = np.nonzero(depth > 0)
    z = depth[v, u]
    pts = np.stack([(u - k[0, 2]) / k[0, 0] * z, (v - k[1, 2]) / k[1, 1] * z, z, np.ones_like(z)])
    t = stamp_ns(dep.header)
    truth = topics["/ground_truth/odom"]
    times = np.array([stamp_ns(m.header) for m in truth])
    j = int(np.clip(np.searchsorted(times, t), 1, len(truth) - 1))
    a, b = truth[j - 1], truth[j]
    s = (t - times[j - 1]) / (times[j] - times[j - 1])
    pa, pb = a.pose.pose.position, b.pose.pose.position
    body = iso(a.pose.pose.orientation, pa)
    body[:3, 3] = (1 - s) * np.array([pa.x, pa.y, pa.z]) + s * np.array([pb.x, pb.y, pb.z])
    world = (body @ body_in_cam @ pts)[:3].T
    return world, v, body[2, 3]


def test_depth_lands_on_the_ground_and_on_the_trunks(camera_data):
    report, topics, truth = camera_data
    cam = camera_in_body(topics)
    trees = np.array([t["world"] for t in truth["trees"]])
    radii = np.array([t["trunk_radius"] for t in truth["trees"]])
    n = len(topics[DEPTH])
    ground_checked = trunk_points = 0
    for index in range(0, n, max(1, n // 12)):
        pts, rows, body_z = world_points(topics, index, cam)
        # The bottom rows look at the ground 1-2 m ahead: it is within a few cm of the
        # ground under the wheels (0.5° slope, 1 cm roughness, stereo error).
        bottom = pts[rows >= 230]
        if len(bottom):
            assert np.abs(np.median(bottom[:, 2]) - body_z) < 0.05
            ground_checked += 1
        # Points below the crowns near a tree axis lie on its bark.
        d = np.linalg.norm(pts[:, None, :2] - trees[None, :, :], axis=2)
        nearest = np.argmin(d, axis=1)
        dist = d[np.arange(len(pts)), nearest]
        low = (pts[:, 2] - body_z > 0.08) & (pts[:, 2] - body_z < 0.25) & (dist < 0.25)
        if low.any():
            gap = dist[low] - radii[nearest[low]]
            assert np.median(np.abs(gap)) < 0.02, f"frame {index}: trunk gap median {np.median(np.abs(gap))}"
            trunk_points += int(low.sum())
    assert ground_checked >= 6
    assert trunk_points > 100


def test_camera_rate_is_validated(orchard_bin, tmp_path):
    for bad in ("0", "-5", "nan", "5000"):
        out = run_orchard(orchard_bin, "sim", "--world", "plot", "--laps", "1", "--camera",
                          f"--camera-rate={bad}", "--out", tmp_path / "x.mcap", check=False)
        assert out.returncode != 0
        assert "--camera-rate" in out.stderr, out.stderr
        assert not (tmp_path / "x.mcap").exists()


def truth_trajectory(topics):
    msgs = topics["/ground_truth/odom"]
    stamps = np.array([stamp_ns(m.header) * 1e-9 for m in msgs])
    xyz = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for m in msgs])
    wxyz = np.array([[m.pose.pose.orientation.w, m.pose.pose.orientation.x, m.pose.pose.orientation.y,
                      m.pose.pose.orientation.z] for m in msgs])
    return PoseTrajectory3D(positions_xyz=xyz, orientations_quat_wxyz=wxyz, timestamps=stamps)


@pytest.fixture(scope="module")
def vo_run(orchard_bin, camera_bag, tmp_path_factory):
    bag, _ = camera_bag
    d = tmp_path_factory.mktemp("vo")
    res = run_orchard(orchard_bin, "vo", bag, "--out", d / "vo.tum", "--slam-out", d / "slam.tum", "--json")
    return d / "vo.tum", json.loads(res.stdout)


def test_visual_odometry_follows_the_drive_as_evo_measures_it(camera_data, vo_run):
    report, topics, _ = camera_data
    out, vo = vo_run
    est = file_interface.read_tum_trajectory_file(str(out))
    assert vo["frames"] == report["camera_frames"] == len(est.timestamps)
    assert vo["lost"] == 0
    ref = truth_trajectory(topics)
    r, e = sync.associate_trajectories(ref, est, max_diff=0.01)
    # evo's ape aligns the estimate it is given in place: each metric gets its own copy.
    ape = evo_ape(copy.deepcopy(r), copy.deepcopy(e), metrics.PoseRelation.translation_part,
                  align=True, correct_scale=True)
    rpe = evo_rpe(copy.deepcopy(r), copy.deepcopy(e), metrics.PoseRelation.translation_part,
                  delta=1, delta_unit=metrics.Unit.frames)
    truth = vo["truth"]
    assert truth["ape_rmse_m"] == pytest.approx(ape.stats["rmse"], rel=1e-6)
    assert truth["ape_max_m"] == pytest.approx(ape.stats["max"], rel=1e-6)
    assert truth["rpe_mean_m"] == pytest.approx(rpe.stats["mean"], rel=1e-6)
    # Two laps of the plot are about 64 m: the odometry stays within 2 % of the distance driven
    # (about 0.5 % on this bag), with a frame-to-frame error well under the 10 cm a frame moves.
    assert ape.stats["rmse"] < 0.02 * truth["path_length_m"]
    assert rpe.stats["mean"] < 0.03
    assert abs(truth["scale"] - 1.0) < 0.03


def test_visual_odometry_refuses_a_bag_without_a_camera(orchard_bin, tmp_path):
    bag = tmp_path / "nocam.mcap"
    run_orchard(orchard_bin, "sim", "--world", "plot", "--laps", "1", "--speed", "0.5", "--out", bag)
    out = run_orchard(orchard_bin, "vo", bag, "--out", tmp_path / "vo.tum", check=False)
    assert out.returncode != 0
    assert "/camera/color/camera_info" in out.stderr and "nocam.mcap" in out.stderr, out.stderr
    assert not (tmp_path / "vo.tum").exists()


def test_loop_closure_pulls_the_second_lap_onto_the_first(camera_data, vo_run):
    _, topics, _ = camera_data
    out, vo = vo_run
    slam = vo["slam"]
    assert slam["loops"] >= 5
    est = file_interface.read_tum_trajectory_file(slam["out"])
    r, e = sync.associate_trajectories(truth_trajectory(topics), est, max_diff=0.01)
    ape = evo_ape(r, e, metrics.PoseRelation.translation_part, align=True, correct_scale=True)
    assert slam["truth"]["ape_rmse_m"] == pytest.approx(ape.stats["rmse"], rel=1e-6)
    # The back end must beat the odometry it starts from, by a margin (0.30 m to 0.05 m here).
    assert ape.stats["rmse"] < 0.5 * vo["truth"]["ape_rmse_m"]
    assert ape.stats["rmse"] < 0.1


def test_every_accepted_loop_joins_two_views_of_the_same_place(camera_data, vo_run):
    _, topics, _ = camera_data
    _, vo = vo_run
    truth = truth_trajectory(topics)
    stamps, xyz = truth.timestamps, truth.positions_xyz
    yaw = [np.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2)) for q in truth.orientations_quat_wxyz]
    loops = vo["slam"]["loop_stamps"]
    assert loops
    for t_from, t_to, inliers in loops:
        i, j = (int(np.argmin(np.abs(stamps - t))) for t in (t_from, t_to))
        assert t_to - t_from > 20.0, "a loop must join different passes"
        apart = np.linalg.norm(xyz[i, :2] - xyz[j, :2])
        turned = abs((yaw[i] - yaw[j] + np.pi) % (2 * np.pi) - np.pi)
        # The truth puts the two keyframes within a metre and 30° of each other.
        assert apart < 1.0 and turned < np.radians(30), (t_from, t_to, apart, np.degrees(turned), inliers)

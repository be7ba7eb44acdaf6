"""`orchard eval ape|rpe --json` must reproduce evo 1.38.1 (APE/RPE statistics and pair counts).

Trajectories are generated here (noise, a rigid transform and a scale error, time offsets, jittered,
missing, duplicated and unsorted stamps, non-unit quaternions) and evaluated both by evo's Python
API, exactly as its command-line tools chain it (load, `sync_with`, `ape` / `rpe`), and by the
orchard binary. Every statistic must agree within 1e-9 relative; statistics that are pure
rounding noise (e.g. the zero minimum after origin alignment) get an absolute floor of 1e-12 times
the largest error. Pair counts must be identical. A few cases also run the `evo_ape` / `evo_rpe`
executables to show that the API path is the command-line path.
"""
import copy
import importlib.machinery
import importlib.util
import json
import pathlib

import numpy as np
import pytest

from conftest import REPO, run_orchard

from evo.core import metrics, sync
from evo.core.trajectory import PoseTrajectory3D
from evo.main_ape import ape as evo_ape
from evo.main_rpe import rpe as evo_rpe
from evo.tools import file_interface

def _load_checker():
    loader = importlib.machinery.SourceFileLoader("check_evo_shared", str(REPO / "scripts" / "check-evo-shared"))
    spec = importlib.util.spec_from_loader(loader.name, loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


CHECKER = _load_checker()

RELATIONS = {
    "full": metrics.PoseRelation.full_transformation,
    "trans_part": metrics.PoseRelation.translation_part,
    "rot_part": metrics.PoseRelation.rotation_part,
    "angle_deg": metrics.PoseRelation.rotation_angle_deg,
    "angle_rad": metrics.PoseRelation.rotation_angle_rad,
    "point_distance": metrics.PoseRelation.point_distance,
    "point_distance_error_ratio": metrics.PoseRelation.point_distance_error_ratio,
}
UNITS = {"f": metrics.Unit.frames, "m": metrics.Unit.meters, "d": metrics.Unit.degrees, "r": metrics.Unit.radians}

# name -> (evo keyword arguments, orchard flags)
ALIGNMENTS = {
    "none": ({}, []),
    "a": ({"align": True}, ["-a"]),
    "as": ({"align": True, "correct_scale": True}, ["-as"]),
    "s": ({"correct_scale": True}, ["-s"]),
    "origin": ({"align_origin": True}, ["--align-origin"]),
    "a_n60": ({"align": True, "n_to_align": 60}, ["-a", "--n-to-align", "60"]),
    "as_n80": ({"align": True, "correct_scale": True, "n_to_align": 80}, ["-as", "--n-to-align", "80"]),
}


# --------------------------------------------------------------------------------------------
# synthetic data


def quat_from_rpy(roll, pitch, yaw):
    """Unit quaternions (x, y, z, w) of intrinsic z-y-x Euler angles."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack([
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ], axis=-1)


def quat_mul(p, q):
    """Hamilton product of (x, y, z, w) quaternions (broadcasting)."""
    px, py, pz, pw = np.moveaxis(p, -1, 0)
    qx, qy, qz, qw = np.moveaxis(q, -1, 0)
    return np.stack([
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
        pw * qw - px * qx - py * qy - pz * qz,
    ], axis=-1)


def quat_rotate(q, v):
    """Rotates vectors v by unit quaternions q (x, y, z, w)."""
    u, w = q[..., :3], q[..., 3:]
    t = 2 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def ground_truth(rng, n, rate):
    """A drive along orchard rows with some 3D wobble; returns stamps, xyz, quats (x, y, z, w)."""
    t = 1_700_000_000.0 + np.arange(n) / rate
    s = np.arange(n) / rate
    xyz = np.stack([2.0 * s + 3 * np.sin(0.21 * s), 6 * np.sin(0.11 * s), 0.3 * np.sin(0.7 * s)], axis=1)
    yaw = 0.11 * 6 * np.cos(0.11 * s) + 0.4 * np.sin(0.05 * s)
    roll = 0.05 * np.sin(1.3 * s)
    pitch = 0.08 * np.sin(0.9 * s + 1.0)
    return t, xyz, quat_from_rpy(roll, pitch, yaw)


def estimate_of(rng, t, xyz, q, *, scale=0.7, noise=0.02, rot_noise=0.01, drift=0.002):
    """A noisy, drifting estimate in another frame and scale."""
    n = len(t)
    dq = quat_from_rpy(*(rng.normal(0, rot_noise, (3, n)) + drift * np.arange(n) / n))
    q_est = quat_mul(q, dq)
    p = xyz + rng.normal(0, noise, xyz.shape) + np.outer(np.arange(n) / n, [0.5, -0.3, 0.1])
    g = quat_from_rpy(0.1, -0.2, 1.2)
    p = scale * quat_rotate(g, p) + np.array([5.0, -2.0, 1.0])
    q_est = quat_mul(np.broadcast_to(g, q_est.shape), q_est)
    return t.copy(), p, q_est


def write_tum(path, t, xyz, q):
    with open(path, "w") as f:
        f.write("# timestamp tx ty tz qx qy qz qw\n")
        for ti, p, qi in zip(t, xyz, q):
            f.write(" ".join(repr(float(v)) for v in (ti, *p, *qi)) + "\n")


def write_kitti(path, xyz, q):
    with open(path, "w") as f:
        for p, qi in zip(xyz, q):
            x, y, z, w = qi / np.linalg.norm(qi)
            r = np.array([
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ])
            m = np.hstack([r, p[:, None]])
            f.write(" ".join(f"{v:.9e}" for v in m.ravel()) + "\n")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Writes the synthetic datasets; returns {name: (format, ref, est, extra orchard/evo options)}."""
    rng = np.random.default_rng(20240611)
    d = tmp_path_factory.mktemp("eval_evo")
    out = {}

    # A: 30 Hz reference; estimate with jittered stamps, 12 % missing, non-unit quaternions.
    t, xyz, q = ground_truth(rng, 900, 30.0)
    te, pe, qe = estimate_of(rng, t, xyz, q)
    keep = np.sort(rng.choice(len(t), int(0.88 * len(t)), replace=False))
    te = te[keep] + rng.uniform(-0.004, 0.004, keep.size)
    pe, qe = pe[keep], qe[keep] * rng.uniform(0.999, 1.001, (keep.size, 1))
    write_tum(d / "a_ref.txt", t, xyz, q)
    write_tum(d / "a_est.txt", te, pe, qe)
    out["A"] = ("tum", d / "a_ref.txt", d / "a_est.txt", {})

    # B: sparse 10 Hz reference, dense 30 Hz estimate (the reference drives the search) whose
    # clock runs 0.05 s late: corrected with --t-offset -0.05 and a larger --t-max-diff.
    t, xyz, q = ground_truth(rng, 1200, 30.0)
    te, pe, qe = estimate_of(rng, t, xyz, q, scale=1.3, noise=0.01)
    write_tum(d / "b_ref.txt", t[::3], xyz[::3], q[::3])
    write_tum(d / "b_est.txt", te + 0.05, pe, qe)
    out["B"] = ("tum", d / "b_ref.txt", d / "b_est.txt", {"t_offset": -0.05, "t_max_diff": 0.02})

    # C: duplicated stamps in the longer (reference) file and stamps exactly between two
    # reference stamps (ties), unsorted estimate order is irrelevant (only the longer is checked).
    t, xyz, q = ground_truth(rng, 500, 20.0)
    t = t.copy()
    t[100] = t[99]
    t[301] = t[300]
    te, pe, qe = estimate_of(rng, t, xyz, q, scale=1.0, noise=0.03)
    idx = np.arange(0, 500, 2)
    te = te[idx] + 0.025 * (np.arange(idx.size) % 3 == 0)
    write_tum(d / "c_ref.txt", t, xyz, q)
    write_tum(d / "c_est.txt", te, pe[idx], qe[idx])
    out["C"] = ("tum", d / "c_ref.txt", d / "c_est.txt", {"t_max_diff": 0.03})

    # D: unsorted stamps in the longer (estimate) file -> evo's linear matching.
    t, xyz, q = ground_truth(rng, 400, 15.0)
    te, pe, qe = estimate_of(rng, t, xyz, q, scale=0.9)
    te = te.copy()
    te[[50, 51]] = te[[51, 50]]
    write_tum(d / "d_ref.txt", t[::2], xyz[::2], q[::2])
    write_tum(d / "d_est.txt", te, pe, qe)
    out["D"] = ("tum", d / "d_ref.txt", d / "d_est.txt", {})

    # E: EuRoC ground-truth CSV at 100 Hz (integer nanosecond stamps, extra columns) as the
    # reference, a 20 Hz TUM estimate.
    t, xyz, q = ground_truth(rng, 1500, 100.0)
    te, pe, qe = estimate_of(rng, t, xyz, q, scale=1.1)
    ns = (np.round((t - 1_700_000_000.0) * 1e9)).astype(np.int64) + 1_403_715_524_907_143_168
    with open(d / "e_ref.csv", "w") as f:
        f.write("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [],"
                " v_RS_R_x [m s^-1]\n")
        for k in range(len(t)):
            x, y, z, w = q[k]
            f.write(",".join([str(ns[k]), *(repr(float(v)) for v in (*xyz[k], w, x, y, z, 0.25))]) + "\n")
    write_tum(d / "e_est.txt", ns[::5] / 1e9 + rng.uniform(-0.002, 0.002, ns[::5].size), pe[::5], qe[::5])
    out["E"] = ("euroc", d / "e_ref.csv", d / "e_est.txt", {})

    # K: KITTI matrices (no stamps, equal lengths, 9 significant digits -> not orthonormal).
    t, xyz, q = ground_truth(rng, 700, 10.0)
    _, pe, qe = estimate_of(rng, t, xyz, q, scale=1.0, noise=0.05)
    write_kitti(d / "k_ref.txt", xyz, q)
    write_kitti(d / "k_est.txt", pe, qe)
    out["K"] = ("kitti", d / "k_ref.txt", d / "k_est.txt", {})
    return out


# --------------------------------------------------------------------------------------------
# evaluation on both sides


def load_evo(fmt, ref, est, extra):
    if fmt == "tum":
        r = file_interface.read_tum_trajectory_file(ref)
        e = file_interface.read_tum_trajectory_file(est)
    elif fmt == "euroc":
        r = file_interface.read_euroc_csv_trajectory(ref)
        e = file_interface.read_tum_trajectory_file(est)
    else:
        r = file_interface.read_kitti_poses_file(ref)
        e = file_interface.read_kitti_poses_file(est)
    if isinstance(r, PoseTrajectory3D) and isinstance(e, PoseTrajectory3D):
        r, e = r.sync_with(e, max_diff=extra.get("t_max_diff", 0.01), offset_2=extra.get("t_offset", 0.0))
    return r, e


_loaded = {}


def evo_stats(kind, dataset, relation, align, rpe_opts=None):
    fmt, ref, est, extra = dataset
    key = (str(ref), str(est))
    if key not in _loaded:
        _loaded[key] = load_evo(fmt, ref, est, extra)
    r, e = copy.deepcopy(_loaded[key])
    kw = ALIGNMENTS[align][0]
    if kind == "ape":
        res = evo_ape(r, e, RELATIONS[relation], **kw)
    else:
        delta, unit, all_pairs, from_ref = rpe_opts
        res = evo_rpe(r, e, RELATIONS[relation], delta=delta, delta_unit=UNITS[unit], all_pairs=all_pairs,
                      pairs_from_reference=from_ref, **kw)
    stats = dict(res.stats)
    stats["pairs"] = int(len(res.np_arrays["error_array"]))
    return stats


def orchard_stats(orchard_bin, kind, dataset, relation, align, rpe_opts=None, check=True):
    fmt, ref, est, extra = dataset
    args = ["eval", kind, ref, est, "--format", fmt, "-r", relation, *ALIGNMENTS[align][1], "--json"]
    if "t_offset" in extra:
        args += ["--t-offset", repr(extra["t_offset"])]
    if "t_max_diff" in extra:
        args += ["--t-max-diff", repr(extra["t_max_diff"])]
    if rpe_opts:
        delta, unit, all_pairs, from_ref = rpe_opts
        args += ["--delta", repr(delta), "--delta-unit", unit]
        args += ["--all-pairs"] if all_pairs else []
        args += ["--pairs-from-reference"] if from_ref else []
    p = run_orchard(orchard_bin, *args, check=False)
    if not check:
        return p
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert len(lines) == 1, p.stdout
    out = json.loads(lines[0])
    assert set(out) == {"max", "mean", "median", "min", "rmse", "sse", "std", "pairs"}
    return out


def assert_same(ours, theirs):
    bad = CHECKER.compare(ours, theirs)
    assert not bad, f"{bad}\nours:  {ours}\ntheirs: {theirs}"


# --------------------------------------------------------------------------------------------
# tests

APE_RELATIONS = ["trans_part", "rot_part", "full", "angle_deg", "angle_rad", "point_distance"]


@pytest.mark.parametrize("align", list(ALIGNMENTS))
@pytest.mark.parametrize("relation", APE_RELATIONS)
@pytest.mark.parametrize("ds", ["A", "K"])
def test_ape_matches_evo(orchard_bin, data, ds, relation, align):
    assert_same(orchard_stats(orchard_bin, "ape", data[ds], relation, align),
                evo_stats("ape", data[ds], relation, align))


@pytest.mark.parametrize("ds", ["B", "C", "D", "E"])
@pytest.mark.parametrize("relation,align", [("trans_part", "as"), ("angle_deg", "a"), ("full", "none")])
def test_ape_association_quirks(orchard_bin, data, ds, relation, align):
    assert_same(orchard_stats(orchard_bin, "ape", data[ds], relation, align),
                evo_stats("ape", data[ds], relation, align))


RPE_DELTAS = [
    (1, "f", False, False),
    (10, "f", False, False),
    (7, "f", True, False),
    (1.0, "m", False, False),
    (4.0, "m", True, False),
    (2.0, "m", False, True),
    (10.0, "d", False, False),
    (0.2, "r", False, False),
    (3.0, "d", True, False),
]
RPE_RELATIONS = ["trans_part", "rot_part", "full", "angle_deg", "angle_rad", "point_distance",
                 "point_distance_error_ratio"]


def rpe_id(o):
    return f"{o[0]}{o[1]}" + ("_all" if o[2] else "") + ("_ref" if o[3] else "")


@pytest.mark.parametrize("rpe_opts", RPE_DELTAS, ids=rpe_id)
@pytest.mark.parametrize("align", ["none", "as", "s"])
@pytest.mark.parametrize("relation", RPE_RELATIONS)
def test_rpe_matches_evo(orchard_bin, data, relation, align, rpe_opts):
    assert_same(orchard_stats(orchard_bin, "rpe", data["A"], relation, align, rpe_opts),
                evo_stats("rpe", data["A"], relation, align, rpe_opts))


@pytest.mark.parametrize("ds", ["B", "C", "E", "K"])
@pytest.mark.parametrize("rpe_opts", [(1, "f", False, False), (2.0, "m", False, False), (2.0, "m", True, False),
                                      (5.0, "d", False, False)], ids=rpe_id)
@pytest.mark.parametrize("relation,align", [("trans_part", "as"), ("angle_deg", "origin"), ("rot_part", "a_n60")])
def test_rpe_other_datasets(orchard_bin, data, ds, relation, align, rpe_opts):
    assert_same(orchard_stats(orchard_bin, "rpe", data[ds], relation, align, rpe_opts),
                evo_stats("rpe", data[ds], relation, align, rpe_opts))


@pytest.mark.parametrize("kind,opts", [("ape", ["-as", "-r", "angle_deg"]),
                                       ("rpe", ["-as", "--delta", "1", "--delta_unit", "m"])])
def test_command_line_tools_agree(orchard_bin, data, tmp_path, kind, opts):
    """The evo executables (with --save_results) give what the API path gives."""
    _, ref, est, _ = data["A"]
    cmd = f"evo_{kind} tum {ref} {est} " + " ".join(opts)
    theirs = CHECKER.run_evo(cmd, tmp_path)
    ours = CHECKER.run_orchard(orchard_bin, CHECKER.orchard_args(cmd), tmp_path)
    assert_same(ours, theirs)


def test_errors_where_evo_errors(orchard_bin, data, tmp_path):
    _, ref, est, _ = data["A"]
    # no pairs for a delta longer than the path
    p = orchard_stats(orchard_bin, "rpe", data["A"], "trans_part", "none", (1e6, "m", False, False), check=False)
    assert p.returncode != 0 and "empty index list" in p.stderr
    with pytest.raises(Exception):
        evo_stats("rpe", data["A"], "trans_part", "none", (1e6, "m", False, False))
    # fractional frame delta
    p = orchard_stats(orchard_bin, "rpe", data["A"], "trans_part", "none", (1.5, "f", False, False), check=False)
    assert p.returncode != 0 and "integer" in p.stderr
    # no matching stamps
    far = tmp_path / "far.txt"
    far.write_text("".join(f"{10.0 + i} 0 0 0 0 0 0 1\n" for i in range(5)))
    p = run_orchard(orchard_bin, "eval", "ape", ref, far, "--json", check=False)
    assert p.returncode != 0 and "no matching timestamps" in p.stderr
    # parsing: trailing space on line 3 fails the whole load, naming the line
    bad = tmp_path / "bad.txt"
    lines = pathlib.Path(est).read_text().splitlines()
    lines[2] += " "
    bad.write_text("\n".join(lines) + "\n")
    p = run_orchard(orchard_bin, "eval", "ape", ref, bad, "--json", check=False)
    assert p.returncode != 0 and f"{bad}:3:" in p.stderr
    with pytest.raises(Exception):
        file_interface.read_tum_trajectory_file(bad)
    # KITTI with unequal pose counts
    _, kref, kest, _ = data["K"]
    short = tmp_path / "short.txt"
    short.write_text("".join(pathlib.Path(kest).read_text().splitlines(keepends=True)[:-3]))
    p = run_orchard(orchard_bin, "eval", "ape", kref, short, "--format", "kitti", "--json", check=False)
    assert p.returncode != 0 and "same number of poses" in p.stderr
    # --align with --align-origin
    p = run_orchard(orchard_bin, "eval", "ape", ref, est, "-a", "--align-origin", check=False)
    assert p.returncode != 0
    p = run_orchard(orchard_bin, "eval", "ape", ref, est, "--format", "bag", check=False)
    assert p.returncode != 0 and "needs --bag" in p.stderr


def test_plots(orchard_bin, data, tmp_path):
    _, ref, est, _ = data["A"]
    for kind in ("ape", "rpe"):
        p = run_orchard(orchard_bin, "eval", kind, ref, est, "-as", "--plot", tmp_path / "plots", "--json")
        json.loads(p.stdout)
        for name in ("trajectory", "error"):
            png = tmp_path / "plots" / f"{kind}_{name}.png"
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_shared_evo_data(orchard_bin, shared_data):
    """evo's own test trajectories, against the recorded evo 1.38.1 results."""
    if shared_data is None or not (shared_data / "evo" / "EVO_RESULTS.csv").exists():
        pytest.skip("shared evo data not available")
    failures = []
    n = CHECKER.check(shared_data / "evo", orchard_bin, log=lambda s: s.startswith("FAIL") and failures.append(s))
    assert n == 0, "\n".join(failures)


# --------------------------------------------------------------------------------------------
# ROS 2 bags (MCAP): evo's `bag2` reader (rosbags) against `--format bag` (orchard-io)

SEP = "=" * 80 + "\n"
TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
POINT = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
VEC3 = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
QUAT = "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
POSE = "MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n"
MSGDEFS = {
    "geometry_msgs/msg/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose\n"
    + SEP + HEADER + SEP + TIME + SEP + POSE + SEP + POINT + SEP + QUAT,
    "geometry_msgs/msg/TransformStamped": "std_msgs/Header header\nstring child_frame_id\n"
    "geometry_msgs/Transform transform\n" + SEP + HEADER + SEP + TIME + SEP
    + "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n" + SEP + VEC3 + SEP + QUAT,
    "nav_msgs/msg/Odometry": "std_msgs/Header header\nstring child_frame_id\n"
    "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"
    + SEP + HEADER + SEP + TIME + SEP
    + "MSG: geometry_msgs/PoseWithCovariance\nPose pose\nfloat64[36] covariance\n" + SEP + POSE + SEP + POINT
    + SEP + QUAT + SEP + "MSG: geometry_msgs/TwistWithCovariance\nTwist twist\nfloat64[36] covariance\n"
    + SEP + "MSG: geometry_msgs/Twist\nVector3 linear\nVector3 angular\n" + SEP + VEC3,
}


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    from mcap_ros2.writer import Writer

    rng = np.random.default_rng(77)
    t, xyz, q = ground_truth(rng, 1000, 50.0)
    te, pe, qe = estimate_of(rng, t, xyz, q, scale=0.9)
    path = tmp_path_factory.mktemp("bag") / "eval.mcap"

    def header(stamp):
        ns = int(round((stamp - 1_700_000_000.0) * 1e9)) + 1_700_000_000 * 1_000_000_000
        return {"stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}, "frame_id": "map"}, ns

    def quat(v):
        return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2]), "w": float(v[3])}

    def point(v):
        return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}

    with open(path, "wb") as f:
        w = Writer(f)
        schemas = {name: w.register_msgdef(name, text) for name, text in MSGDEFS.items()}
        msgs = []
        for k in range(len(t)):
            h, ns = header(t[k])
            msgs.append((ns, "/gt", "geometry_msgs/msg/PoseStamped",
                         {"header": h, "pose": {"position": point(xyz[k]), "orientation": quat(q[k])}}))
        for k in range(0, len(t), 2):
            h, ns = header(te[k] + rng.uniform(-0.004, 0.004))
            msgs.append((ns, "/est", "geometry_msgs/msg/TransformStamped",
                         {"header": h, "child_frame_id": "base",
                          "transform": {"translation": point(pe[k]), "rotation": quat(qe[k])}}))
        for k in range(1, len(t), 3):
            h, ns = header(te[k])
            pose = {"position": point(pe[k] * 1.05), "orientation": quat(qe[k])}
            msgs.append((ns, "/odom", "nav_msgs/msg/Odometry",
                         {"header": h, "child_frame_id": "base", "pose": {"pose": pose, "covariance": [0.0] * 36},
                          "twist": {"twist": {"linear": point([0, 0, 0]), "angular": point([0, 0, 0])},
                                    "covariance": [0.0] * 36}}))
        for ns, topic, typ, msg in sorted(msgs, key=lambda m: m[0]):
            w.write_message(topic, schemas[typ], msg, log_time=ns, publish_time=ns)
        w.finish()
    return path


@pytest.mark.parametrize("kind,ref,est,opts", [
    ("ape", "/gt", "/est", "-as"),
    ("ape", "/odom", "/est", "-a -r angle_deg"),
    ("rpe", "/gt", "/odom", "-as --delta 1 --delta_unit m"),
    ("rpe", "/gt", "/est", "-r full --delta 5"),
])
def test_bag_topics_match_evo(orchard_bin, bag, tmp_path, kind, ref, est, opts):
    theirs = CHECKER.run_evo(f"evo_{kind} bag2 {bag} {ref} {est} {opts}", tmp_path)
    ours = CHECKER.run_orchard(orchard_bin, ["eval", kind, ref, est, "--format", "bag", "--bag", str(bag),
                                             *opts.split(), "--json"], tmp_path)
    assert_same(ours, theirs)

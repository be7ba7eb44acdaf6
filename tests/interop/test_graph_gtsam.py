"""`orchard graph optimize` against GTSAM's Levenberg-Marquardt on the same g2o files.

Both start from the same initial guess (the file's vertices, or the odometry chain when the file
has none) and use GTSAM's default LM parameters. GTSAM anchors the first pose with a tight prior,
orchard holds it fixed. Convention: chi2 = sum e^T Omega e = 2 * GTSAM graph.error.
"""
import json
import math

import numpy as np
import pytest

gtsam = pytest.importorskip("gtsam")

from conftest import run_orchard  # noqa: E402

REL_TOL = 1e-6


def _upper(m):
    n = m.shape[0]
    return [m[i, j] for i in range(n) for j in range(i, n)]


def _fmt(vals):
    return " ".join(repr(float(v)) for v in vals)


def _random_info(rng, d, scale):
    a = rng.normal(size=(d, d)) * 0.3 + np.eye(d)
    m = a @ a.T
    return m * scale


def write_se2_graph(path, n=60, seed=1, vertices=True):
    """Noisy planar loop with correlated information matrices and a few loop closures."""
    rng = np.random.default_rng(seed)
    truth = [gtsam.Pose2(8 * math.cos(a), 8 * math.sin(a), a + math.pi / 2)
             for a in np.linspace(0, 2 * math.pi, n, endpoint=False)]
    edges = [(i, i + 1) for i in range(n - 1)] + [(i, (i + n // 2) % n) for i in range(0, n, 6)]
    lines = []
    meas = {}
    for i, j in edges:
        z = truth[i].between(truth[j]).retract(rng.normal(size=3) * [0.05, 0.05, 0.01])
        meas[(i, j)] = z
        info = _random_info(rng, 3, 50.0)
        lines.append(f"EDGE_SE2 {i} {j} {_fmt([z.x(), z.y(), z.theta()])} {_fmt(_upper(info))}")
    if vertices:
        x = truth[0]
        vlines = [f"VERTEX_SE2 0 {_fmt([x.x(), x.y(), x.theta()])}"]
        for i in range(1, n):
            x = x.compose(meas[(i - 1, i)]).retract(rng.normal(size=3) * 0.02)
            vlines.append(f"VERTEX_SE2 {i} {_fmt([x.x(), x.y(), x.theta()])}")
        lines = vlines + lines
    path.write_text("\n".join(lines) + "\n")


def write_se3_graph(path, n=40, seed=2):
    """Noisy helix with full (correlated) 6x6 information matrices in g2o (t, r) order."""
    rng = np.random.default_rng(seed)
    truth = []
    for k, a in enumerate(np.linspace(0, 3 * math.pi, n)):
        r = gtsam.Rot3.Ypr(a, 0.1 * math.sin(a), 0.05)
        truth.append(gtsam.Pose3(r, np.array([5 * math.cos(a), 5 * math.sin(a), 0.2 * a])))
    edges = [(i, i + 1) for i in range(n - 1)] + [(i, i + n // 2) for i in range(0, n // 2, 4)]
    lines, meas = [], {}
    for i, j in edges:
        noise = np.concatenate([rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.05])
        z = truth[i].between(truth[j]).retract(noise)
        meas[(i, j)] = z
        q = z.rotation().toQuaternion()
        t = z.translation()
        info = _random_info(rng, 6, 20.0)
        lines.append(f"EDGE_SE3:QUAT {i} {j} {_fmt([t[0], t[1], t[2], q.x(), q.y(), q.z(), q.w()])} {_fmt(_upper(info))}")
    x = truth[0]
    vlines = []
    for i in range(n):
        if i > 0:
            x = x.compose(meas[(i - 1, i)]).retract(np.concatenate([rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.03]))
        q = x.rotation().toQuaternion()
        t = x.translation()
        vlines.append(f"VERTEX_SE3:QUAT {i} {_fmt([t[0], t[1], t[2], q.x(), q.y(), q.z(), q.w()])}")
    path.write_text("\n".join(vlines + lines) + "\n")


def gtsam_lm(path, is3d):
    graph, initial = gtsam.readG2o(str(path), is3d)
    k0 = sorted(initial.keys())[0]
    if is3d:
        graph.add(gtsam.PriorFactorPose3(k0, initial.atPose3(k0), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
    else:
        graph.add(gtsam.PriorFactorPose2(k0, initial.atPose2(k0), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    e0 = graph.error(initial)
    opt = gtsam.LevenbergMarquardtOptimizer(graph, initial, gtsam.LevenbergMarquardtParams())
    result = opt.optimize()
    return graph, 2 * e0, 2 * graph.error(result), opt.iterations()


def orchard_optimize(orchard_bin, path, out, *extra):
    p = run_orchard(orchard_bin, "graph", "optimize", path, "--out", out, "--json", *extra)
    lines = [l for l in p.stdout.splitlines() if l.strip()]
    assert len(lines) == 1, p.stdout
    res = json.loads(lines[0])
    for key in ("poses", "edges", "initial_chi2", "final_chi2", "iterations", "seconds", "converged", "stop_reason"):
        assert key in res, key
    return res


def rel(a, b):
    return abs(a - b) / abs(b)


def compare(orchard_bin, tmp_path, path, is3d):
    graph, g_init, g_final, g_iters = gtsam_lm(path, is3d)
    out = tmp_path / (path.stem + "_out.g2o")
    res = orchard_optimize(orchard_bin, path, out)
    # Same starting point and the same cost function: initial chi2 agrees to rounding.
    assert rel(res["initial_chi2"], g_init) < 1e-9, (res["initial_chi2"], g_init)
    assert res["converged"], res
    assert rel(res["final_chi2"], g_final) < REL_TOL, (res["final_chi2"], g_final)
    # The written estimate, evaluated by GTSAM on its own graph, has our final chi2.
    _, est = gtsam.readG2o(str(out), is3d)
    assert rel(2 * graph.error(est), res["final_chi2"]) < 1e-6
    return res, g_iters


def test_se2_synthetic_matches_gtsam(orchard_bin, tmp_path):
    path = tmp_path / "loop2d.g2o"
    write_se2_graph(path)
    res, g_iters = compare(orchard_bin, tmp_path, path, False)
    assert res["poses"] == 60 and res["init"] == "file"
    assert abs(res["iterations"] - g_iters) <= 1


def test_se2_without_vertices_uses_odometry_chain(orchard_bin, tmp_path):
    path = tmp_path / "loop2d_novertex.g2o"
    write_se2_graph(path, n=50, seed=5, vertices=False)
    res, _ = compare(orchard_bin, tmp_path, path, False)
    assert res["init"] == "odometry"


def test_se3_synthetic_matches_gtsam(orchard_bin, tmp_path):
    path = tmp_path / "helix3d.g2o"
    write_se3_graph(path)
    res, g_iters = compare(orchard_bin, tmp_path, path, True)
    assert res["poses"] == 40
    assert abs(res["iterations"] - g_iters) <= 1


def test_gauss_newton_reaches_same_optimum(orchard_bin, tmp_path):
    path = tmp_path / "loop2d_gn.g2o"
    write_se2_graph(path, seed=9)
    _, _, g_final, _ = gtsam_lm(path, False)
    res = orchard_optimize(orchard_bin, path, tmp_path / "gn_out.g2o", "--solver", "gn")
    assert rel(res["final_chi2"], g_final) < 1e-5


def test_malformed_file_reports_line(orchard_bin, tmp_path):
    path = tmp_path / "bad.g2o"
    path.write_text("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0\n")
    p = run_orchard(orchard_bin, "graph", "optimize", path, "--json", check=False)
    assert p.returncode != 0
    assert "line 3" in p.stderr


@pytest.mark.parametrize("name", ["intel", "CSAIL"])
def test_real_datasets_match_gtsam(orchard_bin, shared_data, tmp_path, name):
    if shared_data is None:
        pytest.skip("shared data not available")
    path = shared_data / "posegraph" / f"{name}.g2o"
    if not path.exists():
        pytest.skip(f"{path} missing")
    res, _ = compare(orchard_bin, tmp_path, path, False)
    assert res["init"] == ("odometry" if name == "CSAIL" else "file")


def _add_outliers(path, pairs, seed=3):
    """Appends wrong loop closures (several metres off) to a 2D g2o file."""
    rng = np.random.default_rng(seed)
    with open(path, "a") as f:
        for i, j in pairs:
            z = [rng.uniform(3, 6), rng.uniform(-6, -3), rng.uniform(-2, 2)]
            f.write(f"EDGE_SE2 {i} {j} {_fmt(z)} {_fmt(_upper(np.diag([50.0, 50.0, 200.0])))}\n")


@pytest.mark.parametrize("kernel", ["huber", "cauchy"])
def test_robust_kernels_match_gtsam(orchard_bin, tmp_path, kernel):
    path = tmp_path / f"outliers_{kernel}.g2o"
    write_se2_graph(path, n=60, seed=4)
    _add_outliers(path, [(3, 40), (10, 25), (50, 17)])
    k = 1.345 if kernel == "huber" else 1.0
    graph, initial = gtsam.readG2o(str(path), False)
    robust = gtsam.NonlinearFactorGraph()
    for idx in range(graph.size()):
        f = graph.at(idx)
        i, j = f.keys()
        if abs(i - j) != 1:
            est = gtsam.noiseModel.mEstimator.Huber.Create(k) if kernel == "huber" else gtsam.noiseModel.mEstimator.Cauchy.Create(k)
            noise = gtsam.noiseModel.Robust.Create(est, f.noiseModel())
            f = gtsam.BetweenFactorPose2(i, j, f.measured(), noise)
        robust.add(f)
    robust.add(gtsam.PriorFactorPose2(0, initial.atPose2(0), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    e0 = robust.error(initial)
    opt = gtsam.LevenbergMarquardtOptimizer(robust, initial, gtsam.LevenbergMarquardtParams())
    result = opt.optimize()
    res = orchard_optimize(orchard_bin, path, tmp_path / f"outliers_{kernel}_out.g2o", "--robust", f"{kernel}:{k}")
    # With kernels chi2 is the robustified sum, still 2 * GTSAM's error.
    assert rel(res["initial_chi2"], 2 * e0) < 1e-9
    assert rel(res["final_chi2"], 2 * robust.error(result)) < REL_TOL, (res["final_chi2"], 2 * robust.error(result))


def test_marginals_match_gtsam(orchard_bin, tmp_path):
    path = tmp_path / "marg.g2o"
    write_se2_graph(path, n=30, seed=8)
    graph, initial = gtsam.readG2o(str(path), False)
    graph.add(gtsam.PriorFactorPose2(0, initial.atPose2(0), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-12)
    result = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
    marg = gtsam.Marginals(graph, result)
    res = orchard_optimize(orchard_bin, path, tmp_path / "marg_out.g2o", "--rel-tol", "1e-12", "--abs-tol", "1e-12",
                           "--marginals", "5,17,29")
    got = {m["id"]: np.array(m["covariance"]) for m in res["marginals"]}
    for key in (5, 17, 29):
        want = marg.marginalCovariance(key)
        assert np.abs(got[key] - want).max() <= 1e-6 * np.abs(want).max(), (key, got[key], want)

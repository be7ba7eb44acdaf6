"""`orchard plan` on a freshly mapped block: every lane once, feasible turns, a continuous CSV
path within the vehicle's curvature limit, and a clear refusal when the headland is too short."""
import csv
import json
import math

from conftest import run_orchard

WORLD = """
name = "plan"
seed = 5
[block]
rows = 5
row_length_m = 30.0
row_spacing_m = 5.0
headland_m = 8.0
"""


def mapped(orchard_bin, tmp_path):
    world = tmp_path / "plan.toml"
    world.write_text(WORLD)
    bag, m = tmp_path / "plan.mcap", tmp_path / "plan.map.json"
    run_orchard(orchard_bin, "sim", "--world", world, "--out", bag)
    run_orchard(orchard_bin, "map", bag, "--out", m)
    return m


def test_plan_covers_every_lane_once_with_a_drivable_path(orchard_bin, tmp_path):
    m = mapped(orchard_bin, tmp_path)
    out = tmp_path / "route.csv"
    r = json.loads(run_orchard(orchard_bin, "plan", "--map", m, "--headland-m", "8", "--out", out, "--json").stdout)
    lanes = r["lanes"]
    assert lanes == 4, r
    assert sorted(r["order"]) == list(range(lanes))
    assert len(r["turns"]) == lanes - 1
    # W = 5 m is below 2R (R = 3.63 m): the adjacent U-turn is impossible, so every turn skips.
    assert all(t["kind"] != "simple U-turn" for t in r["turns"]), r["turns"]
    assert all(t["headland_used_m"] <= 8.0 - 0.3 + 1e-6 for t in r["turns"]), r["turns"]
    with open(out) as f:
        rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
    assert abs(rows[-1]["s_m"] - r["length_m"]) < 0.2
    kmax = 1.0 / r["min_turning_radius_m"]
    for a, b in zip(rows, rows[1:]):
        step = math.hypot(b["x_m"] - a["x_m"], b["y_m"] - a["y_m"])
        assert step <= 0.1 + 1e-3, (a, b)
        assert abs(b["heading_rad"] - a["heading_rad"]) <= kmax * 0.1 + 1e-3, (a, b)
        assert abs(b["curvature_per_m"]) <= kmax + 1e-6


def test_plan_refuses_a_short_headland_with_the_numbers(orchard_bin, tmp_path):
    m = mapped(orchard_bin, tmp_path)
    r = run_orchard(orchard_bin, "plan", "--map", m, "--headland-m", "3", check=False)
    assert r.returncode != 0
    assert "S = 3.00 m" in r.stderr and "W = 5.00 m" in r.stderr and "R = 3.63 m" in r.stderr, r.stderr
    assert not (tmp_path / "route.csv").exists()

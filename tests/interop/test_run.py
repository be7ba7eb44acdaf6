"""`orchard run`: the autopilot drives a freshly mapped small block in closed loop; a person in
a lane stops it; a map of another block or a broken map file is refused with a clear error."""
import json

import pytest

from conftest import run_orchard

BLOCK = """
name = "loop"
seed = 7
[block]
rows = 5
row_length_m = 30.0
row_spacing_m = 5.0
headland_m = 8.0
"""

KEYS = ["rows_total", "rows_covered", "entries_attempted", "entries_succeeded", "collisions", "min_clearance_m",
        "lateral_median_m", "lateral_p99_m", "longitudinal_median_m", "longitudinal_p99_m", "sim_seconds", "wall_seconds"]


@pytest.fixture(scope="module")
def mapped(orchard_bin, tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    world = d / "loop.toml"
    world.write_text(BLOCK)
    bag, m = d / "map.mcap", d / "loop.map.json"
    run_orchard(orchard_bin, "sim", "--world", world, "--out", bag)
    run_orchard(orchard_bin, "map", bag, "--out", m)
    return d, world, m


def test_the_autopilot_covers_the_block(orchard_bin, mapped):
    d, world, m = mapped
    out = d / "run.mcap"
    r = json.loads(run_orchard(orchard_bin, "run", "--world", world, "--map", m, "--seed", "3", "--out", out, "--json").stdout)
    assert all(k in r for k in KEYS), r.keys()
    assert r["end"] == "done", r["stop_reason"]
    assert r["rows_total"] == 4 and r["rows_mapped"] == 4
    assert r["rows_covered"] == 4 and r["entries_succeeded"] == 4 and r["entries_attempted"] == 4
    assert r["collisions"] == 0 and r["min_clearance_m"] > 0.0
    assert r["collisions_at"] == [], r["collisions_at"]
    assert r["lateral_median_m"] <= 0.05 and r["lateral_p99_m"] < 0.25, r
    assert r["sim_seconds"] > 0 and out.exists()
    # Linux has a thread clock, so the longest cycle is reported as CPU time too.
    assert r["cycle_max_cpu_us"] > 0 and r["cycle_max_us"] > 0, r
    info = run_orchard(orchard_bin, "info", out).stdout
    for topic in ["/lidar/scan", "/vehicle/joint_states", "/ground_truth/odom", "/estimate/pose", "/cmd/drive"]:
        assert topic in info, info


@pytest.mark.parametrize("kind", ["person", "bin"])
def test_a_person_or_a_bin_in_a_lane_stops_the_vehicle_with_the_reason(orchard_bin, mapped, tmp_path, kind):
    _, _, m = mapped
    world = tmp_path / f"{kind}.toml"
    # The person or the fruit bin stands in lane 0 (between rows 0 and 1), 15 m into the block.
    world.write_text(BLOCK + f'\n[[obstacles]]\nkind = "{kind}"\nposition_m = [15.0, 2.5]\n')
    r = json.loads(run_orchard(orchard_bin, "run", "--world", world, "--map", m, "--seed", "3", "--json").stdout)
    assert r["end"] == "stopped", r
    assert "obstacle" in r["stop_reason"], r["stop_reason"]
    assert r["collisions"] == 0


def test_a_map_that_does_not_match_the_block_stops_the_vehicle_safely(orchard_bin, mapped):
    # The small block's map in the 110 m rows of `flat`: its posts line up with flat's start
    # posts, but its rows end after 30 m where flat's trees go on. The vehicle must not turn
    # into the trees: it stops, says why, and touches nothing.
    _, _, m = mapped
    r = json.loads(run_orchard(orchard_bin, "run", "--world", "flat", "--map", m, "--json").stdout)
    assert r["end"] == "stopped", r
    assert "not explained by a mapped tree row" in r["stop_reason"], r["stop_reason"]
    assert r["collisions"] == 0
    assert r["rows_covered"] < r["rows_total"]


def test_a_map_of_an_unrelated_block_is_refused(orchard_bin, mapped, tmp_path):
    _, _, m = mapped
    far = tmp_path / "far.toml"
    far.write_text(BLOCK.replace('name = "loop"', 'name = "far"').replace("row_length_m = 30.0", "row_length_m = 60.0").replace("row_spacing_m = 5.0", "row_spacing_m = 4.0"))
    r = run_orchard(orchard_bin, "run", "--world", far, "--map", m, check=False)
    assert r.returncode != 0
    assert "not of this world" in r.stderr, r.stderr


def test_a_broken_map_file_names_the_file(orchard_bin, mapped, tmp_path):
    _, world, _ = mapped
    bad = tmp_path / "bad.map.json"
    bad.write_text('{"format": "orchard-block-map", "version": 1, "landmarks": [')
    r = run_orchard(orchard_bin, "run", "--world", world, "--map", bad, check=False)
    assert r.returncode != 0
    assert "bad.map.json" in r.stderr, r.stderr


@pytest.mark.parametrize("flag,value", [("--side-slip-gain", "2"), ("--grade-slip-gain", "nan"), ("--side-slip-gain", "-0.1")])
def test_a_slip_gain_outside_zero_to_one_names_the_flag(orchard_bin, mapped, flag, value):
    _, world, m = mapped
    r = run_orchard(orchard_bin, "run", "--world", world, "--map", m, f"{flag}={value}", check=False)
    assert r.returncode != 0
    assert flag in r.stderr and "[0, 1]" in r.stderr, r.stderr
    assert "panicked" not in r.stderr

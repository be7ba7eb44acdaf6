"""`orchard grid` against readers nobody on this project wrote: the PGM image opened with
Pillow and the map YAML parsed with PyYAML agree with the grid the command reports, and the
A* path it plans runs over free cells only, clear of the occupied ones."""
import csv
import json
import math

import numpy as np
import yaml
from PIL import Image

from conftest import run_orchard

WORLD = """
name = "grid"
seed = 3
[block]
rows = 3
row_length_m = 30.0
row_spacing_m = 5.0
headland_m = 8.0
"""


def built(orchard_bin, tmp_path):
    world = tmp_path / "grid.toml"
    world.write_text(WORLD)
    bag, traj, out = tmp_path / "grid.mcap", tmp_path / "truth.tum", tmp_path / "block.yaml"
    run_orchard(orchard_bin, "sim", "--world", world, "--laps", "1", "--out", bag)
    run_orchard(orchard_bin, "export", "traj", bag, "--topic", "/ground_truth/odom", "--out", traj)
    r = json.loads(run_orchard(orchard_bin, "grid", "build", bag, "--poses", traj, "--out", out, "--json").stdout)
    return out, r


def test_the_image_and_the_yaml_hold_the_grid_reported(orchard_bin, tmp_path):
    out, r = built(orchard_bin, tmp_path)
    meta = yaml.safe_load(out.read_text())
    assert meta["image"] == "block.pgm" and meta["mode"] == "trinary" and meta["negate"] == 0
    assert math.isclose(meta["resolution"], r["resolution_m"])
    assert np.allclose(meta["origin"][:2], r["origin_m"], atol=1e-6) and meta["origin"][2] == 0
    img = np.array(Image.open(tmp_path / meta["image"]))
    assert img.shape == (r["height"], r["width"]) and img.dtype == np.uint8
    assert set(np.unique(img)) <= {0, 205, 254}
    cells = r["cells"]
    assert (img == 0).sum() == cells["occupied"] > 0
    assert (img == 254).sum() == cells["free"] > 0
    assert (img == 205).sum() == cells["unknown"]
    # map_server's reading of the thresholds: 205 is unknown, 254 free, 0 occupied.
    p = (255 - img.astype(float)) / 255
    assert ((p > meta["occupied_thresh"]) == (img == 0)).all()
    assert ((p < meta["free_thresh"]) == (img == 254)).all()


def test_the_planned_path_runs_over_free_cells_clear_of_obstacles(orchard_bin, tmp_path):
    out, r = built(orchard_bin, tmp_path)
    path = tmp_path / "path.csv"
    # Along the start headland, from the row-0 end to past the row-2 end.
    p = json.loads(run_orchard(orchard_bin, "grid", "plan", out, "--from=-4,1", "--to=-4,9",
                               "--inscribed-radius", "0.6", "--out", path, "--json").stdout)
    meta = yaml.safe_load(out.read_text())
    img = np.array(Image.open(tmp_path / meta["image"]))
    res, (ox, oy) = meta["resolution"], meta["origin"][:2]
    occupied = np.argwhere(img == 0)
    with open(path) as f:
        pts = [(float(row["x"]), float(row["y"])) for row in csv.DictReader(f)]
    assert len(pts) == p["points"] >= 2
    assert abs(sum(math.dist(a, b) for a, b in zip(pts, pts[1:])) - p["length_m"]) < 0.01
    for x, y in pts:
        col, row = int((x - ox) / res), img.shape[0] - 1 - int((y - oy) / res)
        assert img[row, col] != 0, (x, y)
    # Nearest occupied cell centre to the path, computed here by brute force: the reported
    # clearance (from the costmap's distance transform), beyond the inscribed radius.
    centres = np.column_stack([ox + (occupied[:, 1] + 0.5) * res, oy + (img.shape[0] - 1 - occupied[:, 0] + 0.5) * res])
    nearest = min(np.hypot(*(centres - q).T).min() for q in pts)
    assert nearest > 0.6
    assert abs(nearest - p["min_clearance_m"]) < 2e-3, (nearest, p)  # the CSV holds millimetres


def test_bad_input_is_refused_naming_what_is_wrong(orchard_bin, tmp_path):
    r = run_orchard(orchard_bin, "grid", "plan", tmp_path / "none.yaml", "--from=0,0", "--to=1,1", check=False)
    assert r.returncode != 0 and "none.yaml" in r.stderr, r.stderr
    r = run_orchard(orchard_bin, "grid", "plan", tmp_path / "none.yaml", "--from=zero", "--to=1,1", check=False)
    assert r.returncode != 0 and "expected `x,y`" in r.stderr, r.stderr
    bad = tmp_path / "bad.tum"
    bad.write_text("0 0 0\n")
    r = run_orchard(orchard_bin, "grid", "build", tmp_path / "missing.mcap", "--poses", bad, "--out", tmp_path / "g.yaml", check=False)
    assert r.returncode != 0 and "bad.tum:1" in r.stderr and "8 fields" in r.stderr, r.stderr
    assert not (tmp_path / "g.yaml").exists() and not (tmp_path / "g.pgm").exists()


def footprint_distance(centres, x, y, heading, rear=-0.5, front=2.5, half_width=0.75):
    """Distance from each point to the vehicle's footprint rectangle at (x, y, heading), in
    the vehicle's frame (0 inside)."""
    c, s = math.cos(heading), math.sin(heading)
    d = centres - (x, y)
    u, v = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
    du = np.maximum(np.maximum(rear - u, u - front), 0)
    dv = np.maximum(np.abs(v) - half_width, 0)
    return np.hypot(du, dv)


def test_a_drive_along_the_headland_keeps_the_footprint_off_every_occupied_cell(orchard_bin, tmp_path):
    out, _ = built(orchard_bin, tmp_path)
    trace = tmp_path / "drive.csv"
    # The default vehicle along the start headland, from the row-0 end to past the row-2 end.
    j = json.loads(run_orchard(orchard_bin, "grid", "drive", out, "--from=-4,1,90", "--to=-4,9,90",
                               "--out", trace, "--json").stdout)
    assert j["reached"] and j["outcome"] == "reached" and j["goal_error_m"] <= 0.2
    with open(trace) as f:
        rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
    assert rows[0]["x"] == -4 and rows[0]["y"] == 1 and abs(rows[0]["heading"] - math.pi / 2) < 1e-3
    assert abs(sum(math.dist((a["x"], a["y"]), (b["x"], b["y"])) for a, b in zip(rows, rows[1:])) - j["length_m"]) < 0.02
    assert abs(rows[-1]["t"] - j["time_s"]) < 0.01 and 8 / 0.5 < j["time_s"] < 60
    # The limits the second paper sets (0.5 m/s, 0.2 m/s²) and the vehicle's steering (30°).
    assert max(r["speed"] for r in rows) <= 0.5 + 1e-3
    accel = max(abs(b["speed"] - a["speed"]) / (b["t"] - a["t"]) for a, b in zip(rows, rows[1:]))
    assert accel <= 0.2 + 0.005, accel
    assert max(abs(r["steer"]) for r in rows) <= math.radians(30) + 1e-3
    # Clearance checked here by brute force over every occupied cell centre of the PGM.
    meta = yaml.safe_load(out.read_text())
    img = np.array(Image.open(tmp_path / meta["image"]))
    res, (ox, oy) = meta["resolution"], meta["origin"][:2]
    occ = np.argwhere(img == 0)
    centres = np.column_stack([ox + (occ[:, 1] + 0.5) * res, oy + (img.shape[0] - 1 - occ[:, 0] + 0.5) * res])
    nearest = min(footprint_distance(centres, r["x"], r["y"], r["heading"]).min() for r in rows)
    assert nearest > 0.1, nearest
    # The command's figure is sampled on a 2.5 cm lattice over the rectangle and bilinear
    # between cell centres: within a few centimetres of the exact one, never above it by more.
    assert abs(nearest - j["min_clearance_m"]) < 0.05, (nearest, j["min_clearance_m"])


def test_a_drive_that_cannot_start_says_why(orchard_bin, tmp_path):
    out, _ = built(orchard_bin, tmp_path)
    r = run_orchard(orchard_bin, "grid", "drive", out, "--from=-4,1,90,3", "--to=-4,9", check=False)
    assert r.returncode != 0 and "expected `x,y` or `x,y,heading_deg`" in r.stderr, r.stderr
    r = run_orchard(orchard_bin, "grid", "drive", out, "--from=-4,1,90", "--to=-4,9,90", "--max-time=nan", check=False)
    assert r.returncode != 0 and "--max-time must be a positive number of seconds" in r.stderr, r.stderr
    # A goal on a trunk: no global path, and nothing written.
    trace = tmp_path / "never.csv"
    r = run_orchard(orchard_bin, "grid", "drive", out, "--from=-4,1", "--to=0,0", "--out", trace, check=False)
    assert r.returncode != 0 and "blocked cell" in r.stderr, r.stderr
    assert not trace.exists()

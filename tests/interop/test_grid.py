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

"""The README's commands run as written (on a small world, so the suite stays fast).

The tour's `orchard ...` lines are taken from README.md itself; `--world flat --laps 2` is
swapped for a two-row world and one lap, and file names are placed in a temporary folder.
"""
import json
import re

from conftest import REPO, run_orchard

SMALL_WORLD = """
name = "small"
seed = 5
[block]
rows = 2
row_length_m = 20.0
"""


def tour_commands():
    text = (REPO / "README.md").read_text()
    block = text.split("## A short tour", 1)[1].split("```", 2)[1]
    return [line.split("#", 1)[0].split() for line in block.splitlines() if line.startswith("orchard ")]


def test_readme_tour_runs(orchard_bin, tmp_path):
    world = tmp_path / "small.toml"
    world.write_text(SMALL_WORLD)
    cmds = tour_commands()
    assert [c[1] for c in cmds][:5] == ["world", "sim", "info", "export", "eval"]
    # The demo writes odometry.tum, which the tour's `eval ape` line compares with truth.
    demo = run_orchard(orchard_bin, "demo", "--worlds", world, "--laps", "1", "--out", tmp_path / "demo", "--json")
    summary = json.loads(demo.stdout)
    assert summary["worlds"][0]["odometry_ape_rmse_m"] > 0
    (tmp_path / "odometry.tum").write_bytes((tmp_path / "demo" / "small" / "odometry.tum").read_bytes())
    for cmd in cmds:
        args = cmd[1:]
        if args[0] == "graph":
            continue  # needs a g2o file; covered by test_graph_gtsam.py
        args = ["small.toml" if a in ("steep", "flat") and i > 0 else a for i, a in enumerate(args)]
        if args[0] == "sim":
            args[args.index("--laps") + 1] = "1"
        args = [str(tmp_path / a) if re.fullmatch(r"[\w.]+\.(mcap|tum|toml|yaml)", a) else a for a in args]
        out = run_orchard(orchard_bin, *args)
        if args[0] == "eval":
            stats = json.loads(out.stdout)
            assert stats["pairs"] > 100 and stats["rmse"] >= 0
        if args[:2] == ["grid", "plan"]:
            path = json.loads(out.stdout)
            assert path["length_m"] >= 3.0 and path["min_clearance_m"] > 0.6, path


def test_demo_reports_both_worlds_by_default_names(orchard_bin):
    out = run_orchard(orchard_bin, "demo", "--help")
    assert "flat,steep" in out.stdout

"""`orchard export geojson` writes RFC 7946 GeoJSON whose distances match the map's metres."""
import json
import math

from conftest import run_orchard

WORLD = """
name = "geo"
seed = 8
[block]
rows = 2
row_length_m = 20.0
"""


def haversine_m(a, b):
    r = 6_371_008.8
    (lon1, lat1), (lon2, lat2) = [(math.radians(x), math.radians(y)) for x, y in (a, b)]
    h = math.sin((lat2 - lat1) / 2) ** 2 + math.cos(lat1) * math.cos(lat2) * math.sin((lon2 - lon1) / 2) ** 2
    return 2 * r * math.asin(math.sqrt(h))


def test_geojson_rows_have_the_map_lengths(orchard_bin, tmp_path):
    world = tmp_path / "geo.toml"
    world.write_text(WORLD)
    bag, m, g = tmp_path / "geo.mcap", tmp_path / "geo.map.json", tmp_path / "geo.geojson"
    run_orchard(orchard_bin, "sim", "--world", world, "--out", bag)
    run_orchard(orchard_bin, "map", bag, "--out", m)
    run_orchard(orchard_bin, "export", "geojson", m, "--lat", "-37.8", "--lon", "145.1", "--heading-deg", "30", "--out", g)
    doc = json.loads(g.read_text())
    assert doc["type"] == "FeatureCollection"
    points = [f for f in doc["features"] if f["geometry"]["type"] == "Point"]
    rows = [f for f in doc["features"] if f["geometry"]["type"] == "LineString"]
    assert len(points) == len(json.loads(m.read_text())["landmarks"])
    assert rows, "a two-row block has rows"
    for r in rows:
        a, b = r["geometry"]["coordinates"]
        # The haversine reference uses a sphere; it differs from WGS84 distances by < 0.35 %.
        length = r["properties"]["length_m"]
        assert abs(haversine_m(a, b) - length) < 0.0035 * length + 0.005
    for p in points:
        lon, lat = p["geometry"]["coordinates"]
        assert abs(lat + 37.8) < 0.01 and abs(lon - 145.1) < 0.01


def test_bad_origin_is_refused(orchard_bin, tmp_path):
    m = tmp_path / "none.map.json"
    m.write_text("{}")
    out = run_orchard(orchard_bin, "export", "geojson", m, "--lat", "0", "--lon", "0", "--out", tmp_path / "x.geojson", check=False)
    assert out.returncode != 0 and "none.map.json" in out.stderr

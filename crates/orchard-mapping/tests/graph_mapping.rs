//! The graph method (`Method::Graph`, landmark graph SLAM) end to end on a small simulated
//! block with nominal noise, against the paper method on the same bags.

mod common;

use common::landmark_errors as errors;
use orchard_mapping::{map_bag, MapOptions, Method};

/// Three rows of 40 m, posts 5 m apart.
const SMALL: &str = r#"
name = "small"
seed = 1
[block]
rows = 3
row_length_m = 40.0
row_spacing_m = 5.0
headland_m = 8.0
"#;

/// Largest block-frame error of a graph-mapped post on these bags (m): measured 0.010-0.018 m
/// over world seeds 1-3 with the trunk landmarks (0.03-0.04 m without them; paper method
/// 0.05-0.13 m on the same bags).
const GRAPH_WORST_M: f64 = 0.04;

fn world(seed: u64) -> orchard_world::World {
    let mut c = orchard_world::parse(SMALL, "small").unwrap();
    c.seed = seed;
    c.noise = orchard_world::config::NoiseConfig {
        profile: "nominal".into(),
        ..Default::default()
    };
    orchard_world::World::build(c).unwrap()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

#[test]
fn graph_error_is_below_the_paper_method_s() {
    for seed in 1..=3 {
        let w = world(seed);
        let dir = tempfile::tempdir().unwrap();
        let bag = common::simulate(&w, dir.path(), "small.mcap", 2);
        let out = map_bag(
            &bag,
            &MapOptions {
                method: Method::Graph,
                ..MapOptions::default()
            },
        )
        .unwrap();
        // Trunks of the outer rows are tracked along both alleys on both laps.
        assert!(
            out.trunk_tracks >= 2 * 2 * 20,
            "seed {seed}: {} trunk tracks",
            out.trunk_tracks
        );
        let graph = out.map;
        let paper = map_bag(
            &bag,
            &MapOptions {
                method: Method::Paper,
                ..MapOptions::default()
            },
        )
        .unwrap()
        .map;
        let (g, p) = (errors(&w, &graph), errors(&w, &paper));
        eprintln!(
            "seed {seed}: graph {} landmarks mean {:.3} max {:.3}; paper {} mean {:.3} max {:.3}",
            g.len(),
            mean(&g),
            g.iter().fold(0.0f64, |a, b| a.max(*b)),
            p.len(),
            mean(&p),
            p.iter().fold(0.0f64, |a, b| a.max(*b))
        );
        assert_eq!(graph.provenance.method, "graph");
        assert_eq!(
            graph.landmarks.len(),
            w.landmarks.len(),
            "seed {seed}: warnings {:?}",
            graph.warnings
        );
        assert_eq!(graph.rows.len(), 3, "seed {seed}: {:?}", graph.rows);
        let worst = g.iter().fold(0.0f64, |a, b| a.max(*b));
        assert!(
            worst < GRAPH_WORST_M,
            "seed {seed}: worst graph error {worst:.3} m"
        );
        assert!(
            graph
                .landmarks
                .iter()
                .all(|l| l.sigma.major_m > 0.0 && l.sigma.major_m < 1.0),
            "seed {seed}: ellipses {:?}",
            graph.landmarks.iter().map(|l| l.sigma).collect::<Vec<_>>()
        );
        assert!(
            mean(&g) < mean(&p),
            "seed {seed}: graph mean {:.3} m, paper mean {:.3} m",
            mean(&g),
            mean(&p)
        );
    }
}

/// A built-in world at `seed`, and the graph-method map of its two-lap mapping drive.
fn graph_map_of_builtin(
    name: &str,
    seed: u64,
) -> (orchard_world::World, orchard_io::map::BlockMap) {
    let mut c =
        orchard_world::parse(orchard_world::builtin::builtin_toml(name).unwrap(), name).unwrap();
    c.seed = seed;
    let w = orchard_world::World::build(c).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let bag = common::simulate(&w, dir.path(), &format!("{name}.mcap"), 2);
    let map = map_bag(
        &bag,
        &MapOptions {
            method: Method::Graph,
            ..MapOptions::default()
        },
    )
    .unwrap()
    .map;
    (w, map)
}

/// `narrow` seed 10 (nominal noise, ten rows 3 m apart): on each lap one end-side post is
/// crossed by the scan plane only once (a glimpse), so each is found by one lap only. The
/// glimpses confirm them, and the rows are paired by their shared direction, not by the
/// cloud's long axis, which those two missing posts tilted by 1.6° (all rows but the first
/// were paired with the wrong end post, 0.42 m mean error).
#[test]
fn posts_glimpsed_once_on_a_lap_are_kept_and_rows_pair_correctly() {
    let (w, map) = graph_map_of_builtin("narrow", 10);
    assert_eq!(
        map.landmarks.len(),
        w.landmarks.len(),
        "warnings {:?}",
        map.warnings
    );
    assert_eq!(map.rows.len(), 10, "{:?}", map.rows);
    assert!(
        map.rows.iter().all(|r| r.direction_rad.abs() < 0.005),
        "{:?}",
        map.rows
    );
    let e = errors(&w, &map);
    assert!(mean(&e) < 0.05, "mean error {:.3} m", mean(&e));
}

/// `flat` seed 19: the sign beside the start headland passes the shape check on one lap and is
/// crossed by one scan line on the other. A glimpse confirms no landmark where a bright object
/// was rejected by shape, so the sign stays out of the map.
#[test]
fn a_glimpse_does_not_confirm_a_sign() {
    let (w, map) = graph_map_of_builtin("flat", 19);
    assert_eq!(
        map.landmarks.len(),
        w.landmarks.len(),
        "warnings {:?}",
        map.warnings
    );
    let sign = w
        .reflectors
        .first()
        .map(|r| r.world)
        .expect("flat has a sign");
    let e = errors(&w, &map);
    assert!(e.iter().all(|d| *d < 0.1), "{e:?} (sign at {sign:?})");
}

/// The world of the TOML `text` with `nominal` noise, and the bag of its two-lap mapping drive
/// (in the returned folder, removed when it is dropped).
fn nominal_drive(
    text: &str,
    name: &str,
) -> (orchard_world::World, tempfile::TempDir, std::path::PathBuf) {
    let mut c = orchard_world::parse(text, name).unwrap();
    c.noise = orchard_world::config::NoiseConfig {
        profile: "nominal".into(),
        ..Default::default()
    };
    let w = orchard_world::World::build(c).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let bag = common::simulate(&w, dir.path(), &format!("{name}.mcap"), 2);
    (w, dir, bag)
}

fn graph_options() -> MapOptions {
    MapOptions {
        method: Method::Graph,
        ..MapOptions::default()
    }
}

/// Ragged row ends: in a real block a row may start or end a metre or two beyond its
/// neighbours. Four rows of 40 m; row 1 ends 2.5 m further out, row 2 starts 1.5 m further in.
/// Every row is still paired, by either method (they share a direction, not a length), and
/// the graph method leaves those two ends off their side's straight line, with a warning,
/// rather than pulling them onto it.
#[test]
fn ragged_row_ends_are_mapped_where_they_stand() {
    let text = SMALL.replace("rows = 3", "rows = 4")
        + "row_start_offsets_m = [0.0, 0.0, -1.5, 0.0]\nrow_end_offsets_m = [0.0, 2.5, 0.0, 0.0]\n";
    let (w, _dir, bag) = nominal_drive(&text, "ragged");
    let paper = map_bag(&bag, &MapOptions::default()).unwrap().map;
    assert_eq!(paper.rows.len(), 4, "paper method: {:?}", paper.rows);
    let map = map_bag(&bag, &graph_options()).unwrap().map;
    assert_eq!(map.landmarks.len(), 8, "warnings {:?}", map.warnings);
    assert_eq!(map.rows.len(), 4, "{:?}", map.rows);
    let lengths: Vec<f64> = map.rows.iter().map(|r| r.length_m).collect();
    let truth = [42.0, 44.5, 40.5, 42.0];
    for (r, (l, t)) in lengths.iter().zip(truth).enumerate() {
        assert!(
            (l - t).abs() < 0.1,
            "row {r}: {l:.3} m, truly {t} m ({lengths:?})"
        );
    }
    assert!(
        map.warnings
            .iter()
            .any(|m| m.contains("2 row-end posts") && m.contains("ragged")),
        "{:?}",
        map.warnings
    );
    let e = errors(&w, &map);
    assert!(
        e.iter().all(|&x| x < GRAPH_WORST_M),
        "errors {e:?} (worst allowed {GRAPH_WORST_M} m)"
    );
}

/// Curved rows on a level block: three rows of 40 m bowing 0.4 m at their middle. Held to a
/// straight line their trunks would be mapped up to 0.4 m off; the bow is found, the rows are
/// not held straight, with a warning, and the mapped trunks stand where the trees are.
#[test]
fn bowed_rows_on_a_level_block_are_not_held_straight() {
    let text = SMALL.to_string() + "row_bow_m = 0.4\n";
    let (w, _dir, bag) = nominal_drive(&text, "bowed");
    let map = map_bag(&bag, &graph_options()).unwrap().map;
    assert!(
        map.warnings.iter().any(|m| m.contains("curved rows")),
        "{:?}",
        map.warnings
    );
    // The block frame's origin is row 0's start post and its x axis runs along the rows, as
    // the world's (heading 0): each mapped trunk against the nearest true tree.
    let origin = w.row_end_post(0, orchard_world::RowEnd::Start).unwrap();
    let mut off: Vec<f64> = map
        .trunks
        .iter()
        .map(|t| {
            let p = orchard_core::Vec2::new(t.position_m[0], t.position_m[1]) + origin;
            w.trees
                .iter()
                .map(|tree| (orchard_core::Vec2::from(tree.world) - p).norm())
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    off.sort_by(f64::total_cmp);
    let median = off[off.len() / 2];
    assert!(
        off.len() > 40 && median < 0.08,
        "median {median:.3} m over {} trunks",
        off.len()
    );
    let e = errors(&w, &map);
    assert!(mean(&e) < 0.05, "posts: {e:?}");
}

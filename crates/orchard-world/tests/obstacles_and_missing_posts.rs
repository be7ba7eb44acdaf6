//! Placed obstacles (`[[obstacles]]`) and missing posts (`landmarks.missing`): they parse,
//! validate with the key named, stand in the ray-cast scene (or are absent from it) and reach
//! the ground truth; worlds without them serialise as before.

use orchard_core::{Vec2, Vec3};
use orchard_world::config::ObstacleKind;
use orchard_world::scene::ObjectKind;
use orchard_world::{load, parse, LandmarkKind, Material, ObstacleFootprint, RowEnd, World};

/// Three rows 5 m apart and 24 m long; flat ground so heights are easy to reason about.
const BASE: &str = r#"
name = "obstacles"
seed = 3
[block]
rows = 3
row_length_m = 24.0
row_spacing_m = 5.0
[terrain]
roughness_m = 0.0
"#;

fn build(extra: &str) -> Result<World, String> {
    parse(&format!("{BASE}{extra}"), "test.toml")
        .and_then(World::build)
        .map_err(|e| e.to_string())
}

fn error_of(extra: &str) -> String {
    match build(extra) {
        Ok(_) => panic!("world should have been rejected:\n{extra}"),
        Err(e) => e,
    }
}

/// Casts a horizontal ray at 0.5 m above the ground from `from` towards `to` (block frame).
fn cast(w: &World, from: [f64; 2], to: [f64; 2]) -> Option<orchard_world::Hit> {
    let (a, b) = (w.to_world(Vec2::from(from)), w.to_world(Vec2::from(to)));
    let z = w.scene.terrain().height(a) + 0.5;
    let d = (b - a).normalize();
    w.scene.cast(
        Vec3::new(a.x, a.y, z),
        Vec3::new(d.x, d.y, 0.0),
        30.0,
        1,
        &mut w.scene.scratch(),
    )
}

const PERSON_AND_BIN: &str = r#"
[[obstacles]]
kind = "person"
position_m = [6.0, 2.5]
[[obstacles]]
kind = "bin"
position_m = [14.0, 2.5]
heading_deg = 45.0
"#;

#[test]
fn person_and_bin_stand_in_the_scene_with_diffuse_surfaces() {
    let w = build(PERSON_AND_BIN).unwrap();
    assert_eq!(w.obstacles.len(), 2);
    let person = &w.obstacles[0];
    assert_eq!(person.kind, ObstacleKind::Person);
    assert_eq!(person.height, 1.75);
    assert_eq!(
        person.footprint,
        ObstacleFootprint::Circle {
            center: person.world,
            radius: 0.25
        }
    );
    let hit = cast(&w, [1.0, 2.5], [6.0, 2.5]).expect("the person is seen");
    assert!((hit.range - 4.75).abs() < 1e-9, "range {}", hit.range);
    assert_eq!(hit.material, Material::Clothing);
    assert!(!hit.material.is_retro());
    assert!(matches!(
        w.scene.objects()[hit.object.unwrap()].kind,
        ObjectKind::Obstacle(0)
    ));

    // The bin, turned 45°, shows a corner to a ray along the alley: 0.6·√2 m from its centre.
    let bin = &w.obstacles[1];
    let ObstacleFootprint::Box { corners } = bin.footprint else {
        panic!("a bin is a box")
    };
    for c in corners {
        assert!(((Vec2::from(c) - Vec2::from(bin.world)).norm() - 0.6 * 2f64.sqrt()).abs() < 1e-9);
    }
    let hit = cast(&w, [10.0, 2.5], [14.0, 2.5]).expect("the bin is seen");
    assert!(
        (hit.range - (4.0 - 0.6 * 2f64.sqrt())).abs() < 1e-6,
        "range {}",
        hit.range
    );
    assert_eq!(hit.material, Material::Plastic);
    // Across its face at right angles to a side: the face 0.6 m from the centre, head on.
    let s = 2f64.sqrt();
    let hit = cast(&w, [14.0 - s, 2.5 - s], [14.0, 2.5]).unwrap();
    assert!(
        (hit.range - 1.4).abs() < 1e-6 && (hit.cos_incidence - 1.0).abs() < 1e-9,
        "{hit:?}"
    );
    // A ray at 1.2 m passes over the 0.8 m bin (and nothing else is in the alley).
    let a = w.to_world(Vec2::new(10.0, 2.5));
    let over = w.scene.cast(
        Vec3::new(a.x, a.y, 1.2),
        Vec3::new(1.0, 0.0, 0.0),
        8.0,
        1,
        &mut w.scene.scratch(),
    );
    assert!(over.is_none(), "{over:?}");
}

#[test]
fn obstacles_reach_the_truth_and_worlds_without_them_serialise_as_before() {
    let w = build(PERSON_AND_BIN).unwrap();
    let truth = serde_json::to_value(w.truth()).unwrap();
    assert_eq!(truth["obstacles"][0]["kind"], "person");
    assert_eq!(truth["obstacles"][1]["footprint"]["shape"], "box");
    let flat = load("flat", None).unwrap();
    let t = serde_json::to_value(flat.truth()).unwrap();
    assert!(t.get("obstacles").is_none() && t.get("missing_landmarks").is_none());
    let text = toml::to_string(&flat.config).unwrap();
    assert!(
        !text.contains("obstacles") && !text.contains("\nmissing ="),
        "{text}"
    );
    // And a world with them round-trips through its TOML.
    let back = parse(&toml::to_string(&w.config).unwrap(), "round-trip").unwrap();
    assert_eq!(back, w.config);
}

#[test]
fn bad_obstacles_are_rejected_with_the_key() {
    let e = error_of("[[obstacles]]\nkind = \"dog\"\nposition_m = [1.0, 2.5]\n");
    assert!(e.contains("dog") && e.contains("person"), "{e}");
    let e = error_of("[[obstacles]]\nkind = \"person\"\nposition = [1.0, 2.5]\n");
    assert!(e.contains("position"), "{e}");
    let e = error_of("[[obstacles]]\nkind = \"person\"\nposition_m = [1.0, 2.5]\n[[obstacles]]\nkind = \"bin\"\nposition_m = [100.0, 2.5]\n");
    assert!(
        e.contains("obstacles[1].position_m") && e.contains("block"),
        "{e}"
    );
    let e = error_of("[[obstacles]]\nkind = \"bin\"\nposition_m = [1.0, 2.5]\nradius_m = 0.5\n");
    assert!(e.contains("obstacles[0].radius_m"), "{e}");
    let e = error_of(
        "[[obstacles]]\nkind = \"person\"\nposition_m = [1.0, 2.5]\nsize_m = [1.0, 1.0]\n",
    );
    assert!(e.contains("obstacles[0].size_m"), "{e}");
    let e =
        error_of("[[obstacles]]\nkind = \"bin\"\nposition_m = [1.0, 2.5]\nsize_m = [1.0, -1.0]\n");
    assert!(e.contains("obstacles[0].size_m[1]"), "{e}");
    let e = error_of("[[obstacles]]\nkind = \"person\"\nposition_m = [1.0, 2.5]\nheight_m = 0.0\n");
    assert!(e.contains("obstacles[0].height_m"), "{e}");
}

#[test]
fn a_fallen_post_is_a_low_box_along_its_heading() {
    let w = build(
        "[[obstacles]]\nkind = \"fallen_post\"\nposition_m = [6.0, 2.5]\nheading_deg = 90.0\n",
    )
    .unwrap();
    let o = &w.obstacles[0];
    assert_eq!(o.height, 0.1);
    let ObstacleFootprint::Box { corners } = o.footprint else {
        panic!("a box")
    };
    let ys: Vec<f64> = corners.iter().map(|c| c[1]).collect();
    assert!(
        (ys.iter().cloned().fold(f64::MIN, f64::max) - 3.6).abs() < 1e-9,
        "2.2 m across the alley: {ys:?}"
    );
    // A ray at 0.5 m passes over it.
    assert!(cast(&w, [1.0, 2.5], [6.0, 2.5]).is_none_or(|h| h.range > 5.5));
}

#[test]
fn missing_posts_leave_the_scene_and_keep_the_other_ids() {
    let full = build("").unwrap();
    let w = build("[landmarks]\nmissing = [3, { row = 2, end = \"start\" }]\n").unwrap();
    assert_eq!(w.landmarks.len(), full.landmarks.len() - 2);
    let ids: Vec<usize> = w.missing_landmarks.iter().map(|l| l.id).collect();
    assert_eq!(ids, [3, 4]);
    assert_eq!(
        w.missing_landmarks[1].kind,
        LandmarkKind::RowEnd {
            row: 2,
            end: RowEnd::Start
        }
    );
    for l in &w.landmarks {
        assert_eq!(
            Some(l),
            full.landmarks.iter().find(|f| f.id == l.id),
            "every other post is where it was"
        );
    }
    // Where post 3 stood, a ray along its row's end sees no post.
    let p3 = full.landmarks[3].block;
    let seen = |w: &World| {
        cast(w, [p3[0], p3[1] - 2.5], p3)
            .filter(|h| h.range < 3.0)
            .and_then(|h| h.object)
            .map(|k| w.scene.objects()[k].kind)
    };
    assert!(matches!(seen(&full), Some(ObjectKind::Post(3))));
    assert_eq!(seen(&w), None, "nothing within 3 m where the post stood");
    let truth = serde_json::to_value(w.truth()).unwrap();
    assert_eq!(truth["missing_landmarks"][0]["id"], 3);
    // A missing post is still where the row ends.
    assert_eq!(
        w.row_end_post(2, RowEnd::Start),
        full.row_end_post(2, RowEnd::Start)
    );
    assert_eq!(
        w.row_end_post(2, RowEnd::Start),
        Some(Vec2::from(w.missing_landmarks[1].world))
    );
    assert_eq!(w.row_end_post(3, RowEnd::Start), None, "no fourth row");
}

#[test]
fn bad_missing_posts_are_rejected_with_the_key() {
    let e = error_of("[landmarks]\nmissing = [6]\n");
    assert!(
        e.contains("landmarks.missing[0]") && e.contains("0..6"),
        "{e}"
    );
    let e = error_of("[landmarks]\nmissing = [{ row = 3, end = \"end\" }]\n");
    assert!(e.contains("landmarks.missing[0].row"), "{e}");
    let e = error_of("[landmarks]\nmissing = [1, 1]\n");
    assert!(e.contains("landmarks.missing[1]"), "{e}");
    let e = error_of("[landmarks]\nmissing = [{ row = 1, end = \"middle\" }]\n");
    assert!(e.contains("missing"), "{e}");
}

//! Malformed and contradictory world files are rejected with messages that name the key;
//! every built-in world builds; the same seed builds the same scene.

use orchard_world::{builtin, load, parse, RowEnd, World, WorldError};

fn error_of(text: &str) -> String {
    match parse(text, "test.toml").and_then(World::build) {
        Ok(_) => panic!("world should have been rejected:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn unknown_key_is_rejected_with_its_name() {
    let e = error_of("[block]\nrow_spaceing_m = 5.0\n");
    assert!(
        e.contains("row_spaceing_m") && e.contains("test.toml"),
        "{e}"
    );
}

#[test]
fn unknown_section_is_rejected() {
    let e = error_of("[blok]\nrows = 3\n");
    assert!(e.contains("blok"), "{e}");
}

#[test]
fn wrong_type_names_key_and_line() {
    let e = error_of("seed = 1\n[block]\nrows = \"eight\"\n");
    assert!(e.contains("rows") && e.contains("line 3"), "{e}");
}

#[test]
fn negative_spacing_names_the_key() {
    let e = error_of("[block]\nrow_spacing_m = -5.0\n");
    assert!(
        e.contains("block.row_spacing_m") && e.contains("> 0"),
        "{e}"
    );
}

#[test]
fn branches_above_canopy_top_are_contradictory() {
    let e = error_of("[trees]\nlowest_branch_m = [2.0, 4.0]\ncanopy_height_m = [3.0, 3.5]\n");
    assert!(e.contains("trees.lowest_branch_m"), "{e}");
}

#[test]
fn reversed_range_is_rejected() {
    let e = error_of("[trees]\ntrunk_radius_m = [0.08, 0.04]\n");
    assert!(
        e.contains("trees.trunk_radius_m") && e.contains("low <= high"),
        "{e}"
    );
}

#[test]
fn tape_above_post_top_is_rejected() {
    let e = error_of("[landmarks]\ntape_height_m = 2.5\npost_height_m = 2.0\n");
    assert!(e.contains("landmarks.tape_height_m"), "{e}");
}

#[test]
fn rows_narrower_than_vehicle_are_rejected() {
    let e = error_of("[block]\nrow_spacing_m = 1.2\n[vehicle]\nwidth_m = 1.5\n");
    assert!(
        e.contains("block.row_spacing_m") && e.contains("vehicle.width_m"),
        "{e}"
    );
}

#[test]
fn unknown_noise_profile_lists_the_known_ones() {
    let e = error_of("[noise]\nprofile = \"icy\"\n");
    assert!(
        e.contains("noise.profile") && e.contains("nominal") && e.contains("icy"),
        "{e}"
    );
}

#[test]
fn out_of_range_noise_override_is_rejected() {
    let e = error_of("[noise]\nlidar_dropout = 1.5\n");
    assert!(e.contains("noise.lidar_dropout"), "{e}");
}

#[test]
fn corner_landmarks_outside_margin_are_rejected() {
    let e = error_of("[block]\nside_margin_m = 3.0\n[landmarks]\ncorner_landmarks = true\ncorner_offset_m = 4.5\n");
    assert!(e.contains("landmarks.corner_offset_m"), "{e}");
}

#[test]
fn too_steep_hill_is_rejected() {
    let e = error_of(
        "[terrain]\nhills = [{ center_m = [0.0, 0.0], radius_m = 1.0, height_m = 5.0 }]\n",
    );
    assert!(e.contains("terrain.hills[0]"), "{e}");
}

#[test]
fn missing_file_and_unknown_name_are_explained() {
    match load("no-such-world", None) {
        Err(WorldError::Unknown { name, builtins }) => {
            assert_eq!(name, "no-such-world");
            assert!(
                builtins.contains("flat")
                    && builtins.contains("steep")
                    && builtins.contains("narrow")
            );
        }
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn every_builtin_builds_with_posts_at_both_row_ends() {
    for name in builtin::builtin_names() {
        let w = load(name, None).unwrap_or_else(|e| panic!("{name}: {e}"));
        let corners = if w.config.landmarks.corner_landmarks {
            4
        } else {
            0
        };
        assert_eq!(
            w.landmarks.len(),
            2 * w.config.block.rows + corners,
            "{name}"
        );
        assert!(!w.trees.is_empty());
    }
    let steep = load("steep", None).unwrap();
    assert!(steep.config.landmarks.corner_landmarks);
    let narrow = load("narrow", None).unwrap();
    assert!(
        narrow.config.block.row_spacing_m < narrow.min_turning_radius(),
        "narrow rows must be narrower than R"
    );
}

#[test]
fn same_seed_same_scene_other_seed_other_scene() {
    let a = load("flat", Some(5)).unwrap();
    let b = load("flat", Some(5)).unwrap();
    let c = load("flat", Some(6)).unwrap();
    assert_eq!(a.trees, b.trees);
    assert_eq!(a.landmarks, b.landmarks);
    assert_ne!(a.trees, c.trees);
}

#[test]
fn resolved_world_round_trips_through_toml() {
    let w = load("steep", None).unwrap();
    let text = toml::to_string(&w.config).unwrap();
    let back = parse(&text, "round-trip").unwrap();
    assert_eq!(back, w.config);
}

#[test]
fn ragged_row_ends_move_each_row_s_trees_and_posts() {
    let text = "[block]\nrows = 3\nrow_length_m = 20.0\ntree_spacing_m = 2.0\n\
                row_start_offsets_m = [0.0, 1.5, -0.5]\nrow_end_offsets_m = [0.0, -2.0, 3.0]\n\
                [trees]\nmissing_fraction = 0.0\nposition_jitter_m = 0.0\n";
    let w = parse(text, "test.toml").and_then(World::build).unwrap();
    let post = |row: usize, end: RowEnd| w.to_block(w.row_end_post(row, end).unwrap());
    let b = &w.config.block;
    for (row, start, end) in [(0, -1.0, 21.0), (1, -2.5, 19.0), (2, -0.5, 24.0)] {
        assert!(
            (post(row, RowEnd::Start).x - start).abs() < 1e-9,
            "row {row}"
        );
        assert!((post(row, RowEnd::End).x - end).abs() < 1e-9, "row {row}");
        let xs: Vec<f64> = w
            .trees
            .iter()
            .filter(|t| t.row == row)
            .map(|t| w.to_block(orchard_core::Vec2::from(t.world)).x)
            .collect();
        assert!(
            (xs[0] - (start + b.post_offset_m)).abs() < 1e-9,
            "row {row}: {xs:?}"
        );
        assert!(
            xs.last().unwrap() <= &(end - b.post_offset_m + 1e-9),
            "row {row}: {xs:?}"
        );
        assert!(
            xs.last().unwrap() > &(end - b.post_offset_m - b.tree_spacing_m),
            "row {row}"
        );
    }
    // The headlands begin at the outermost posts.
    assert_eq!(b.x_extent(), (-2.5 - b.headland_m, 24.0 + b.headland_m));
}

#[test]
fn bad_row_end_offsets_are_rejected_with_the_key() {
    let e = error_of("[block]\nrows = 3\nrow_end_offsets_m = [0.0, 1.0]\n");
    assert!(
        e.contains("block.row_end_offsets_m")
            && e.contains("one per row (3 rows)")
            && e.contains("2 offsets"),
        "{e}"
    );
    let e = error_of("[block]\nrows = 2\nrow_length_m = 10.0\nrow_start_offsets_m = [0.0, -9.0]\n");
    assert!(
        e.contains("block.row_start_offsets_m[1]") && e.contains("row 1"),
        "{e}"
    );
}

#[test]
fn bowed_rows_curve_through_their_end_posts() {
    let text =
        "[block]\nrows = 2\nrow_length_m = 20.0\ntree_spacing_m = 2.0\npost_offset_m = 1.0\n\
                row_bow_m = 0.5\n[trees]\nmissing_fraction = 0.0\nposition_jitter_m = 0.0\n";
    let w = parse(text, "test.toml").and_then(World::build).unwrap();
    for row in 0..2 {
        let y0 = row as f64 * w.config.block.row_spacing_m;
        for end in [RowEnd::Start, RowEnd::End] {
            let p = w.to_block(w.row_end_post(row, end).unwrap());
            assert!(
                (p.y - y0).abs() < 1e-12,
                "posts stay on the row's line: {p:?}"
            );
        }
        for t in w.trees.iter().filter(|t| t.row == row) {
            let p = w.to_block(orchard_core::Vec2::from(t.world));
            // Posts at x = -1 and 21: the parabola peaks at x = 10.
            let u = (p.x - 10.0) / 11.0;
            assert!((p.y - y0 - 0.5 * (1.0 - u * u)).abs() < 1e-9, "{p:?}");
        }
    }
    let e = error_of("[block]\nrow_spacing_m = 4.0\nrow_bow_m = 1.5\n");
    assert!(e.contains("block.row_bow_m") && e.contains("±1 m"), "{e}");
}

//! g2o reader/writer behaviour: round trips, odometry initialisation, warnings, and clear errors
//! (with line numbers) for malformed lines, bad information matrices, NaNs and disconnected
//! graphs.

use orchard_graph::g2o::{parse_g2o, to_g2o_string, write_g2o, InitMode};
use orchard_graph::{optimize, GraphError, Params, Variable};

const SMALL: &str = "# a comment\n\
VERTEX_SE2 0 0 0 0\n\
VERTEX_SE2 1 1.1 0.1 0.05\n\
VERTEX_SE2 2 2.0 0.2 0.1\n\
EDGE_SE2 0 1 1 0 0 100 0 0 100 0 1000\n\
EDGE_SE2 1 2 1 0 0 100 0 0 100 0 1000\n\
EDGE_SE2 0 2 2 0 0 100 0 0 100 0 1000\n\
FIX 0\n";

fn err_of(text: &str) -> GraphError {
    parse_g2o(text, InitMode::File).expect_err("should fail")
}

#[test]
fn reads_and_round_trips() {
    let f = parse_g2o(SMALL, InitMode::File).unwrap();
    assert_eq!((f.graph.len(), f.edges, f.vertex_lines), (3, 3, 3));
    assert!(f.graph.fixed()[0]);
    let text = to_g2o_string(&f.graph);
    let back = parse_g2o(&text, InitMode::File).unwrap();
    for (a, b) in back.graph.values().iter().zip(f.graph.values()) {
        match (a, b) {
            (Variable::Pose2(a), Variable::Pose2(b)) => {
                assert!(orchard_core::se2::local(a, b).norm() < 1e-15)
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    assert_eq!(back.graph.factors().len(), f.graph.factors().len());
    assert_eq!(back.graph.fixed(), f.graph.fixed());
}

#[test]
fn se3_information_is_permuted_and_restored() {
    let info: Vec<String> = (0..21)
        .map(|k| {
            if [0, 6, 11, 15, 18, 20].contains(&k) {
                format!("{}", k + 1)
            } else {
                "0".into()
            }
        })
        .collect();
    let text = format!(
        "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 0 0 0 0 0 1\nEDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1 {}\n",
        info.join(" ")
    );
    let f = parse_g2o(&text, InitMode::File).unwrap();
    match &f.graph.factors()[0].kind {
        orchard_graph::FactorKind::BetweenSe3 { info, .. } => {
            // g2o diagonal (t: 1, 7, 12; r: 16, 19, 21) -> (r, t) order.
            let d: Vec<f64> = (0..6).map(|k| info[(k, k)]).collect();
            assert_eq!(d, vec![16.0, 19.0, 21.0, 1.0, 7.0, 12.0]);
        }
        other => panic!("unexpected {other:?}"),
    }
    let back = parse_g2o(&to_g2o_string(&f.graph), InitMode::File).unwrap();
    assert_eq!(back.graph.factors(), f.graph.factors());
}

#[test]
fn no_vertices_means_odometry_chain() {
    let text = "EDGE_SE2 0 1 1 0 1.5707963267948966 1 0 0 1 0 1\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\nEDGE_SE2 2 0 1 1 0 1 0 0 1 0 1\n";
    let f = parse_g2o(text, InitMode::File).unwrap();
    assert_eq!(f.initialised_from_edges, 3);
    match &f.graph.values()[2] {
        Variable::Pose2(p) => {
            assert!((p.translation.x - 1.0).abs() < 1e-12 && (p.translation.y - 1.0).abs() < 1e-12);
        }
        other => panic!("unexpected {other:?}"),
    }
    // With --init odometry the file's vertex values are ignored.
    let f = parse_g2o(SMALL, InitMode::Odometry).unwrap();
    match &f.graph.values()[2] {
        Variable::Pose2(p) => {
            assert!((p.translation.x - 2.0).abs() < 1e-12 && p.translation.y.abs() < 1e-12)
        }
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn landmarks_are_read_and_initialised() {
    let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n\
                EDGE_SE2_XY 0 7 2 1 10 0 10\nEDGE_SE2_XY 1 7 1 1 10 0 10\n";
    let mut f = parse_g2o(text, InitMode::File).unwrap();
    assert_eq!(f.graph.len(), 3);
    match &f.graph.values()[2] {
        Variable::Point2(p) => assert!((p.x - 2.0).abs() < 1e-12 && (p.y - 1.0).abs() < 1e-12),
        other => panic!("unexpected {other:?}"),
    }
    f.graph.anchor_if_needed();
    let r = optimize(&mut f.graph, &Params::default()).unwrap();
    assert!(r.final_chi2 < 1e-12);
}

#[test]
fn unknown_tags_warn_and_comments_are_skipped() {
    let text = format!(
        "{SMALL}PARAMS_SE2OFFSET 0 0 0 0\n# trailing comment\nEDGE_FOO 1 2\nEDGE_FOO 1 3\n"
    );
    let f = parse_g2o(&text, InitMode::File).unwrap();
    assert_eq!(f.warnings.len(), 2, "{:?}", f.warnings);
    assert!(f
        .warnings
        .iter()
        .any(|w| w.contains("EDGE_FOO") && w.contains("2 line")));
    assert!(
        f.warnings.iter().any(|w| w.starts_with("line 9:")),
        "{:?}",
        f.warnings
    );
}

#[test]
fn malformed_lines_report_line_numbers() {
    let e = err_of("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0\n");
    assert!(matches!(e, GraphError::Parse { line: 2, .. }), "{e}");
    assert!(e.to_string().starts_with("line 2:"));
    let e = err_of("VERTEX_SE2 0 0 0 0\n\nEDGE_SE2 0 1 1 0 zero 1 0 0 1 0 1\n");
    assert!(matches!(e, GraphError::Parse { line: 3, .. }), "{e}");
    let e = err_of("VERTEX_SE2 x 0 0 0\n");
    assert!(matches!(e, GraphError::Parse { line: 1, .. }), "{e}");
    let e = err_of("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 0 1 0 0\n");
    assert!(e.to_string().contains("duplicate vertex 0"), "{e}");
    let e = err_of("VERTEX_SE2 0 0 0 0\nFIX 4\n");
    assert!(matches!(e, GraphError::Parse { line: 2, .. }), "{e}");
    let e = err_of("VERTEX_SE2 0 0 0 0\nVERTEX_XY 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n");
    assert!(matches!(e, GraphError::Parse { line: 3, .. }), "{e}");
}

#[test]
fn non_positive_definite_information_is_rejected() {
    let e = err_of("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 -1 0 1\n");
    assert!(
        matches!(&e, GraphError::NotPositiveDefinite { context } if context == "line 3"),
        "{e}"
    );
    let e = err_of("EDGE_SE2 0 1 1 0 0 1 2 0 1 0 1\n");
    assert!(
        matches!(&e, GraphError::NotPositiveDefinite { context } if context == "line 1"),
        "{e}"
    );
}

#[test]
fn nans_are_rejected() {
    let e = err_of("VERTEX_SE2 0 0 nan 0\n");
    assert!(
        matches!(&e, GraphError::NonFinite { context } if context == "line 1"),
        "{e}"
    );
    let e = err_of("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 inf 0 1\n");
    assert!(
        matches!(&e, GraphError::NonFinite { context } if context == "line 3"),
        "{e}"
    );
}

#[test]
fn disconnected_graph_is_an_error() {
    let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 5 0 0 0\nVERTEX_SE2 6 1 0 0\n\
                EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 5 6 1 0 0 1 0 0 1 0 1\n";
    let mut f = parse_g2o(text, InitMode::File).unwrap();
    assert_eq!(f.graph.anchor_if_needed(), Some(0));
    let e = optimize(&mut f.graph, &Params::default()).expect_err("disconnected");
    assert!(
        matches!(
            e,
            GraphError::Disconnected {
                unanchored: 2,
                components: 1,
                example: 5
            }
        ),
        "{e}"
    );
}

#[test]
fn atomic_write_replaces_file() {
    let dir = std::env::temp_dir().join(format!("orchard-graph-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("out.g2o");
    std::fs::write(&path, "old").unwrap();
    let f = parse_g2o(SMALL, InitMode::File).unwrap();
    write_g2o(&f.graph, &path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with("VERTEX_SE2 0"));
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn se3_points_round_trip_with_offset_parameter() {
    let text = "PARAMS_SE3OFFSET 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_TRACKXYZ 1 1 2 3\n\
                EDGE_SE3_TRACKXYZ 0 1 0 1 2 3 10 0 0 10 0 10\nFIX 0\n";
    let f = parse_g2o(text, InitMode::File).unwrap();
    let back = parse_g2o(&to_g2o_string(&f.graph), InitMode::File).unwrap();
    assert_eq!(back.graph.factors(), f.graph.factors());
    assert_eq!(back.graph.values(), f.graph.values());
    let bad = "PARAMS_SE3OFFSET 0 0.1 0 0 0 0 0 1\nVERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_TRACKXYZ 1 1 2 3\n\
               EDGE_SE3_TRACKXYZ 0 1 0 1 2 3 10 0 0 10 0 10\n";
    let e = parse_g2o(bad, InitMode::File).expect_err("offset");
    assert!(matches!(e, GraphError::Parse { line: 4, .. }), "{e}");
}

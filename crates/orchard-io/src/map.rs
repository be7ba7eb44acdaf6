//! The block map file (`docs/map-format.md`): a versioned JSON document holding the mapped
//! landmarks (position, 1-sigma ellipse), the rows they delimit, the block frame and the map's
//! provenance.
//!
//! Writing is atomic (a temporary file beside the target, then a rename), so a reader never
//! sees half a map. Reading checks the format tag and version first and names the file and the
//! offending key in every error (`map::tests::errors_name_file_and_key`).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Value of the `format` key of every map file.
pub const MAP_FORMAT: &str = "orchard-block-map";
/// Version written by this software; readers accept exactly this version.
pub const MAP_VERSION: u32 = 1;

/// A mapped orchard block.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockMap {
    /// Always [`MAP_FORMAT`].
    pub format: String,
    /// Always [`MAP_VERSION`] when written by this software.
    pub version: u32,
    /// The block frame the landmark positions are given in.
    pub block_frame: BlockFrame,
    /// Landmarks, ids unique.
    pub landmarks: Vec<MapLandmark>,
    /// Rows, each between two landmarks.
    pub rows: Vec<MapRow>,
    /// Tree trunks mapped as landmarks (the graph method; absent from older maps and from
    /// the paper method's).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub trunks: Vec<MapTrunk>,
    /// Where the map came from.
    pub provenance: Provenance,
    /// Non-fatal problems found while mapping (empty for a clean map).
    #[serde(default)]
    pub warnings: Vec<String>,
}

/// The block frame: origin at the start-corner landmark, x along the rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockFrame {
    /// Origin of the block frame in the mapping (odometry) frame (m).
    pub origin_odom_m: [f64; 2],
    /// Heading of the block x axis in the mapping (odometry) frame (rad).
    pub heading_odom_rad: f64,
    /// Id of the landmark at the origin, if any.
    pub origin_landmark: Option<usize>,
}

/// What a landmark marks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LandmarkRole {
    /// The taped post at one end of a row.
    RowEnd,
    /// An extra corner landmark (the first paper's steep-block constraint).
    Corner,
    /// Not assigned to the block structure.
    Unknown,
}

/// Which end of the rows a landmark stands at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// The headland with the start corner (block x ≈ 0).
    Start,
    /// The opposite headland.
    End,
}

/// A 1-sigma error ellipse.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Ellipse {
    /// Semi-major axis (m).
    pub major_m: f64,
    /// Semi-minor axis (m).
    pub minor_m: f64,
    /// Angle of the major axis from the block x axis (rad).
    pub angle_rad: f64,
}

/// One mapped landmark.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapLandmark {
    /// Id, unique in the map.
    pub id: usize,
    /// Position in the block frame (m).
    pub position_m: [f64; 2],
    /// Position in the mapping (odometry) frame (m).
    pub position_odom_m: [f64; 2],
    /// Covariance in the block frame, `[xx, xy, yy]` (m²).
    pub covariance_m2: [f64; 3],
    /// 1-sigma ellipse of `covariance_m2`.
    pub sigma: Ellipse,
    /// Role in the block structure.
    pub role: LandmarkRole,
    /// Headland side, when assigned.
    pub side: Option<Side>,
    /// Row index (0 at the start corner), when assigned.
    pub row: Option<usize>,
    /// Number of merged sightings.
    pub sightings: usize,
    /// Number of separate passes it was seen in.
    pub passes: usize,
}

/// One mapped tree trunk: where its axis stands at the height of the lidar's low band.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapTrunk {
    /// Position in the block frame (m).
    pub position_m: [f64; 2],
    /// The row it stands in (its line between the row's end posts), when assigned.
    pub row: Option<usize>,
}

/// One row of trees, between its two end landmarks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapRow {
    /// Row index, 0 at the start corner.
    pub index: usize,
    /// Landmark id at the start side.
    pub start_landmark: usize,
    /// Landmark id at the end side.
    pub end_landmark: usize,
    /// Direction from start to end, block frame (rad).
    pub direction_rad: f64,
    /// Distance between the two landmarks (m).
    pub length_m: f64,
    /// How far the row bows at its middle (m, to the left of start → end), on a parabola
    /// through its two end posts: at a fraction t of the way the row stands
    /// 4·bow·t·(1 − t) off the straight line between them. 0 for a straight row; written only
    /// when not 0, so maps of straight rows, and older maps, hold no such key.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub bow_m: f64,
}

/// Largest bow a map may give a row, as a fraction of its length: at a quarter the row leaves
/// its end posts at 45° to the line between them, far past any planted row.
pub const MAX_BOW_PER_LENGTH: f64 = 0.25;

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// Where a map came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// Source bag (as given on the command line).
    pub bag: String,
    /// Mapping method (`paper`, ...).
    pub method: String,
    /// Software name and version that wrote the map.
    pub software: String,
    /// Method parameters, free-form.
    #[serde(default)]
    pub parameters: serde_json::Map<String, serde_json::Value>,
}

/// Why a map could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum MapFileError {
    /// File-system failure.
    #[error("{}: {op}: {source}", path.display())]
    Io {
        /// File concerned.
        path: PathBuf,
        /// Operation.
        op: &'static str,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// Not JSON at all.
    #[error("{}: not valid JSON: {source}", path.display())]
    Json {
        /// File concerned.
        path: PathBuf,
        /// Cause.
        #[source]
        source: serde_json::Error,
    },
    /// A key is missing or holds the wrong kind of value.
    #[error("{}: key {key}: {message}", path.display())]
    Key {
        /// File concerned.
        path: PathBuf,
        /// Key path, e.g. `landmarks[3].position_m`.
        key: String,
        /// What is wrong.
        message: String,
    },
}

impl BlockMap {
    /// An empty map of the current version.
    pub fn new(block_frame: BlockFrame, provenance: Provenance) -> Self {
        BlockMap {
            format: MAP_FORMAT.into(),
            version: MAP_VERSION,
            block_frame,
            landmarks: Vec::new(),
            rows: Vec::new(),
            trunks: Vec::new(),
            provenance,
            warnings: Vec::new(),
        }
    }

    /// A synthetic block of straight rows along x, for tests and examples: row i's end posts at
    /// (`x_start`, `ys[i]`) (landmark 2i, start side) and (`x_end`, `ys[i]`) (landmark 2i + 1,
    /// end side), each with an isotropic 1σ of `sigma_m`, seen twice; the block frame is the
    /// odometry frame, with its origin at landmark 0's odometry position.
    pub fn straight_rows(ys: &[f64], x_start: f64, x_end: f64, sigma_m: f64) -> Self {
        let mut m = BlockMap::new(
            BlockFrame {
                origin_odom_m: [0.0, 0.0],
                heading_odom_rad: 0.0,
                origin_landmark: Some(0),
            },
            Provenance {
                bag: "synthetic".into(),
                method: "synthetic".into(),
                software: format!("orchard-io {}", env!("CARGO_PKG_VERSION")),
                parameters: Default::default(),
            },
        );
        let cov = [sigma_m * sigma_m, 0.0, sigma_m * sigma_m];
        for (row, &y) in ys.iter().enumerate() {
            for (k, (x, side)) in [(x_start, Side::Start), (x_end, Side::End)]
                .into_iter()
                .enumerate()
            {
                m.landmarks.push(MapLandmark {
                    id: 2 * row + k,
                    position_m: [x, y],
                    position_odom_m: [x, y],
                    covariance_m2: cov,
                    sigma: ellipse_of(cov),
                    role: LandmarkRole::RowEnd,
                    side: Some(side),
                    row: Some(row),
                    sightings: 8,
                    passes: 2,
                });
            }
            m.rows.push(MapRow {
                index: row,
                start_landmark: 2 * row,
                end_landmark: 2 * row + 1,
                direction_rad: 0.0,
                length_m: (x_end - x_start).abs(),
                bow_m: 0.0,
            });
        }
        m
    }

    /// Writes the map as pretty JSON, atomically (temporary file + rename).
    pub fn write(&self, path: &Path) -> Result<(), MapFileError> {
        let io = |op: &'static str| {
            let path = path.to_path_buf();
            move |source| MapFileError::Io { path, op, source }
        };
        let text = serde_json::to_string_pretty(self).map_err(|source| MapFileError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "map".into());
        let tmp = path.with_file_name(format!(".{name}.tmp{}", std::process::id()));
        std::fs::write(&tmp, text.as_bytes()).map_err(io("write temporary file"))?;
        std::fs::rename(&tmp, path).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            MapFileError::Io {
                path: path.to_path_buf(),
                op: "rename temporary file",
                source: e,
            }
        })
    }

    /// Reads and checks a map file.
    pub fn read(path: &Path) -> Result<Self, MapFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| MapFileError::Io {
            path: path.to_path_buf(),
            op: "read",
            source,
        })?;
        Self::from_json(&text, path)
    }

    /// Parses map JSON; `path` labels errors.
    pub fn from_json(text: &str, path: &Path) -> Result<Self, MapFileError> {
        let key = |key: &str, message: String| MapFileError::Key {
            path: path.to_path_buf(),
            key: key.into(),
            message,
        };
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|source| MapFileError::Json {
                path: path.to_path_buf(),
                source,
            })?;
        let obj = value
            .as_object()
            .ok_or_else(|| key("(top level)", "expected an object".into()))?;
        match obj.get("format").and_then(|v| v.as_str()) {
            Some(MAP_FORMAT) => {}
            other => {
                return Err(key(
                    "format",
                    format!("expected {MAP_FORMAT:?}, found {other:?}"),
                ))
            }
        }
        match obj.get("version").and_then(|v| v.as_u64()) {
            Some(v) if v == MAP_VERSION as u64 => {}
            other => {
                return Err(key(
                    "version",
                    format!("this software reads version {MAP_VERSION}, found {other:?}"),
                ))
            }
        }
        // Deserialise element by element so errors can name the key path.
        for list in ["landmarks", "rows", "trunks"] {
            let items = match obj.get(list) {
                Some(items) => items,
                None if list == "trunks" => continue,
                None => return Err(key(list, "missing".into())),
            };
            let items = items
                .as_array()
                .ok_or_else(|| key(list, "expected an array".into()))?;
            for (i, item) in items.iter().enumerate() {
                let r = match list {
                    "landmarks" => serde_json::from_value::<MapLandmark>(item.clone()).map(|_| ()),
                    "rows" => serde_json::from_value::<MapRow>(item.clone()).map(|_| ()),
                    _ => serde_json::from_value::<MapTrunk>(item.clone()).map(|_| ()),
                };
                r.map_err(|e| key(&format!("{list}[{i}]"), e.to_string()))?;
            }
        }
        for field in ["block_frame", "provenance"] {
            let v = obj.get(field).ok_or_else(|| key(field, "missing".into()))?;
            let r = if field == "block_frame" {
                serde_json::from_value::<BlockFrame>(v.clone()).map(|_| ())
            } else {
                serde_json::from_value::<Provenance>(v.clone()).map(|_| ())
            };
            r.map_err(|e| key(field, e.to_string()))?;
        }
        let map: BlockMap =
            serde_json::from_value(value).map_err(|e| key("(top level)", e.to_string()))?;
        let mut ids = std::collections::BTreeSet::new();
        for (i, l) in map.landmarks.iter().enumerate() {
            if !ids.insert(l.id) {
                return Err(key(
                    &format!("landmarks[{i}].id"),
                    format!("duplicate id {}", l.id),
                ));
            }
            if !(l.position_m.iter().all(|v| v.is_finite())) {
                return Err(key(
                    &format!("landmarks[{i}].position_m"),
                    "not finite".into(),
                ));
            }
        }
        for (i, t) in map.trunks.iter().enumerate() {
            if !(t.position_m.iter().all(|v| v.is_finite())) {
                return Err(key(&format!("trunks[{i}].position_m"), "not finite".into()));
            }
            if let Some(row) = t.row.filter(|&r| !map.rows.iter().any(|x| x.index == r)) {
                return Err(key(
                    &format!("trunks[{i}].row"),
                    format!("no row with index {row}"),
                ));
            }
        }
        for (i, r) in map.rows.iter().enumerate() {
            for (k, id) in [
                ("start_landmark", r.start_landmark),
                ("end_landmark", r.end_landmark),
            ] {
                if !ids.contains(&id) {
                    return Err(key(
                        &format!("rows[{i}].{k}"),
                        format!("no landmark with id {id}"),
                    ));
                }
            }
            if !(r.direction_rad.is_finite()) {
                return Err(key(
                    &format!("rows[{i}].direction_rad"),
                    "not finite".into(),
                ));
            }
            if !(r.length_m.is_finite() && r.length_m > 0.0) {
                return Err(key(
                    &format!("rows[{i}].length_m"),
                    format!("expected a positive length, found {}", r.length_m),
                ));
            }
            // A bow of a quarter of the length already leaves the row at 45° to its chord.
            if !(r.bow_m.is_finite() && r.bow_m.abs() <= MAX_BOW_PER_LENGTH * r.length_m) {
                return Err(key(
                    &format!("rows[{i}].bow_m"),
                    format!(
                        "expected at most {MAX_BOW_PER_LENGTH} of the row's {:.1} m length \
                         ({:.2} m) either way, found {}",
                        r.length_m,
                        MAX_BOW_PER_LENGTH * r.length_m,
                        r.bow_m
                    ),
                ));
            }
        }
        Ok(map)
    }

    /// Landmark by id.
    pub fn landmark(&self, id: usize) -> Option<&MapLandmark> {
        self.landmarks.iter().find(|l| l.id == id)
    }
}

/// The 1-sigma ellipse of a 2×2 covariance `[xx, xy, yy]`.
pub fn ellipse_of(cov: [f64; 3]) -> Ellipse {
    let [a, b, c] = cov;
    let mean = 0.5 * (a + c);
    let d = (0.25 * (a - c) * (a - c) + b * b).sqrt();
    let (l1, l2) = ((mean + d).max(0.0), (mean - d).max(0.0));
    Ellipse {
        major_m: l1.sqrt(),
        minor_m: l2.sqrt(),
        angle_rad: 0.5 * (2.0 * b).atan2(a - c),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> BlockMap {
        let mut m = BlockMap::new(
            BlockFrame {
                origin_odom_m: [1.0, 2.0],
                heading_odom_rad: 0.1,
                origin_landmark: Some(0),
            },
            Provenance {
                bag: "run.mcap".into(),
                method: "paper".into(),
                software: "orchard 0.1.0".into(),
                parameters: Default::default(),
            },
        );
        for (id, x) in [(0usize, 0.0), (1, 110.0)] {
            m.landmarks.push(MapLandmark {
                id,
                position_m: [x, 0.0],
                position_odom_m: [x, 0.0],
                covariance_m2: [0.01, 0.0, 0.0025],
                sigma: ellipse_of([0.01, 0.0, 0.0025]),
                role: LandmarkRole::RowEnd,
                side: Some(if id == 0 { Side::Start } else { Side::End }),
                row: Some(0),
                sightings: 10,
                passes: 2,
            });
        }
        m.rows.push(MapRow {
            index: 0,
            start_landmark: 0,
            end_landmark: 1,
            direction_rad: 0.0,
            length_m: 110.0,
            bow_m: 0.0,
        });
        m
    }

    #[test]
    fn straight_rows_pairs_each_row_with_its_two_end_posts() {
        let m = BlockMap::straight_rows(&[0.0, 5.0], -1.0, 111.0, 0.1);
        assert_eq!(m.landmarks.len(), 4);
        assert_eq!(m.rows[1].start_landmark, 2);
        assert_eq!(m.rows[1].end_landmark, 3);
        assert_eq!(m.landmarks[3].position_m, [111.0, 5.0]);
        assert_eq!(m.landmarks[3].side, Some(Side::End));
        assert!((m.rows[0].length_m - 112.0).abs() < 1e-12);
        assert!((m.landmarks[0].sigma.major_m - 0.1).abs() < 1e-12);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.map.json");
        m.write(&p).unwrap();
        assert_eq!(BlockMap::read(&p).unwrap(), m);
    }

    #[test]
    fn round_trips_through_an_atomic_write() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.map.json");
        let m = sample();
        m.write(&p).unwrap();
        assert_eq!(BlockMap::read(&p).unwrap(), m);
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "no temporary file left behind"
        );
    }

    #[test]
    fn errors_name_file_and_key() {
        let p = Path::new("bad.map.json");
        let mut v = serde_json::to_value(sample()).unwrap();
        v["landmarks"][1]["position_m"] = serde_json::json!("here");
        let e = BlockMap::from_json(&v.to_string(), p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.map.json") && e.contains("landmarks[1]"),
            "{e}"
        );
        v = serde_json::to_value(sample()).unwrap();
        v["version"] = serde_json::json!(99);
        let e = BlockMap::from_json(&v.to_string(), p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("key version"), "{e}");
        v = serde_json::to_value(sample()).unwrap();
        v["rows"][0]["end_landmark"] = serde_json::json!(7);
        let e = BlockMap::from_json(&v.to_string(), p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("rows[0].end_landmark"), "{e}");
        assert!(BlockMap::from_json("{", p)
            .unwrap_err()
            .to_string()
            .contains("not valid JSON"));
    }

    #[test]
    fn a_row_bowing_more_than_a_quarter_of_its_length_is_refused_by_key() {
        let p = Path::new("bow.map.json");
        let mut v = serde_json::to_value(sample()).unwrap();
        v["rows"][0]["bow_m"] = serde_json::json!(0.8);
        let m = BlockMap::from_json(&v.to_string(), p).unwrap();
        assert_eq!(m.rows[0].bow_m, 0.8);
        v["rows"][0]["bow_m"] = serde_json::json!(-50.0);
        let e = BlockMap::from_json(&v.to_string(), p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bow.map.json") && e.contains("rows[0].bow_m") && e.contains("-50"),
            "{e}"
        );
        v["rows"][0]["bow_m"] = serde_json::json!(0.0);
        v["rows"][0]["length_m"] = serde_json::json!(0.0);
        let e = BlockMap::from_json(&v.to_string(), p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("rows[0].length_m"), "{e}");
    }

    #[test]
    fn trunks_are_optional_and_checked() {
        let p = Path::new("t.map.json");
        let mut m = sample();
        let text = serde_json::to_string(&m).unwrap();
        assert!(
            !text.contains("trunks"),
            "a map without trunks writes no trunks key"
        );
        assert_eq!(BlockMap::from_json(&text, p).unwrap(), m);
        m.trunks.push(MapTrunk {
            position_m: [1.2, 0.1],
            row: Some(0),
        });
        m.trunks.push(MapTrunk {
            position_m: [2.4, 5.0],
            row: None,
        });
        let v = serde_json::to_value(&m).unwrap();
        assert_eq!(BlockMap::from_json(&v.to_string(), p).unwrap(), m);
        let mut bad = v.clone();
        bad["trunks"][1]["position_m"] = serde_json::json!([1.0]);
        let e = BlockMap::from_json(&bad.to_string(), p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("t.map.json") && e.contains("trunks[1]"), "{e}");
        let mut bad = v;
        bad["trunks"][0]["row"] = serde_json::json!(3);
        let e = BlockMap::from_json(&bad.to_string(), p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("trunks[0].row") && e.contains("no row with index 3"),
            "{e}"
        );
    }

    #[test]
    fn ellipse_of_diagonal_covariance() {
        let e = ellipse_of([0.04, 0.0, 0.01]);
        assert!(
            (e.major_m - 0.2).abs() < 1e-12
                && (e.minor_m - 0.1).abs() < 1e-12
                && e.angle_rad.abs() < 1e-12
        );
    }
}

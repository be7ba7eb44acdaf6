//! GeoJSON export of a block map (RFC 7946): landmarks as Points, rows as LineStrings, in WGS84
//! longitude/latitude, given the geodetic position of the block-frame origin and the heading of
//! its x axis.
//!
//! Block-frame metres go to east/north by the heading rotation, then to degrees on the WGS84
//! ellipsoid's local tangent plane: Δφ = n / M(φ₀), Δλ = e / (N(φ₀)·cos φ₀), with M and N the
//! meridian and prime-vertical radii of curvature. Over an orchard block (< 2 km) the flat-plane
//! error is below a centimetre.

use serde_json::{json, Value};

use crate::map::BlockMap;

/// WGS84 semi-major axis (m).
const WGS84_A: f64 = 6_378_137.0;
/// WGS84 first eccentricity squared.
const WGS84_E2: f64 = 6.694_379_990_14e-3;

/// Where the block frame sits on the Earth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeodeticOrigin {
    /// Latitude of the block-frame origin (degrees, WGS84).
    pub lat_deg: f64,
    /// Longitude of the block-frame origin (degrees, WGS84).
    pub lon_deg: f64,
    /// Heading of the block x axis: degrees counter-clockwise from east (ENU).
    pub heading_deg: f64,
}

/// Why an export is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeoJsonError {
    /// Latitude outside (−90°, 90°) or longitude outside [−180°, 180°], or not finite.
    #[error("geodetic origin must have latitude in (-90, 90) and longitude in [-180, 180] degrees, got ({lat}, {lon})")]
    BadOrigin {
        /// Latitude given.
        lat: f64,
        /// Longitude given.
        lon: f64,
    },
}

impl GeodeticOrigin {
    /// (longitude, latitude) in degrees of a block-frame point (m).
    ///
    /// ```
    /// use orchard_io::geojson::GeodeticOrigin;
    /// let o = GeodeticOrigin { lat_deg: 45.0, lon_deg: 7.0, heading_deg: 90.0 };
    /// // 111.1 m along a north-pointing x axis is about 0.001° of latitude at 45°.
    /// let (lon, lat) = o.to_lon_lat([111.13, 0.0]);
    /// assert!((lat - 45.001).abs() < 1e-5 && (lon - 7.0).abs() < 1e-9);
    /// ```
    pub fn to_lon_lat(&self, p: [f64; 2]) -> (f64, f64) {
        let h = self.heading_deg.to_radians();
        let east = h.cos() * p[0] - h.sin() * p[1];
        let north = h.sin() * p[0] + h.cos() * p[1];
        let phi = self.lat_deg.to_radians();
        let s = phi.sin();
        let w = (1.0 - WGS84_E2 * s * s).sqrt();
        let m = WGS84_A * (1.0 - WGS84_E2) / (w * w * w);
        let n = WGS84_A / w;
        let lat = self.lat_deg + (north / m).to_degrees();
        let lon = self.lon_deg + (east / (n * phi.cos())).to_degrees();
        (lon, lat)
    }
}

/// Pieces of the line of a curved row (one with a `bow_m`): a 0.8 m bow over 100 m leaves the
/// chords within 3 mm of the parabola.
pub const CURVED_ROW_SEGMENTS: usize = 16;

/// The map as a GeoJSON FeatureCollection.
pub fn to_geojson(map: &BlockMap, origin: &GeodeticOrigin) -> Result<Value, GeoJsonError> {
    let ok = origin.lat_deg.is_finite()
        && origin.lon_deg.is_finite()
        && origin.lat_deg.abs() < 90.0
        && origin.lon_deg.abs() <= 180.0
        && origin.heading_deg.is_finite();
    if !ok {
        return Err(GeoJsonError::BadOrigin {
            lat: origin.lat_deg,
            lon: origin.lon_deg,
        });
    }
    let mut features = Vec::new();
    for l in &map.landmarks {
        let (lon, lat) = origin.to_lon_lat(l.position_m);
        features.push(json!({
            "type": "Feature",
            "geometry": { "type": "Point", "coordinates": [lon, lat] },
            "properties": {
                "kind": "landmark", "id": l.id, "role": l.role, "side": l.side, "row": l.row,
                "sigma_major_m": l.sigma.major_m, "sigma_minor_m": l.sigma.minor_m,
                "block_xy_m": l.position_m,
            },
        }));
    }
    for r in &map.rows {
        let (Some(a), Some(b)) = (map.landmark(r.start_landmark), map.landmark(r.end_landmark))
        else {
            continue;
        };
        // A straight row is its two posts; a curved one (`bow_m`) its parabola, in
        // `CURVED_ROW_SEGMENTS` pieces.
        let (pa, pb) = (a.position_m, b.position_m);
        let n = if r.bow_m == 0.0 {
            1
        } else {
            CURVED_ROW_SEGMENTS
        };
        let (dx, dy) = (pb[0] - pa[0], pb[1] - pa[1]);
        let len = dx.hypot(dy).max(1e-12);
        let coordinates: Vec<[f64; 2]> = (0..=n)
            .map(|k| {
                let t = k as f64 / n as f64;
                let off = 4.0 * r.bow_m * t * (1.0 - t) / len;
                let p = match k {
                    0 => pa,
                    k if k == n => pb,
                    _ => [pa[0] + t * dx - off * dy, pa[1] + t * dy + off * dx],
                };
                let (lon, lat) = origin.to_lon_lat(p);
                [lon, lat]
            })
            .collect();
        let mut properties = json!({ "kind": "row", "index": r.index, "length_m": r.length_m });
        if r.bow_m != 0.0 {
            properties["bow_m"] = json!(r.bow_m);
        }
        features.push(json!({
            "type": "Feature",
            "geometry": { "type": "LineString", "coordinates": coordinates },
            "properties": properties,
        }));
    }
    Ok(
        json!({ "type": "FeatureCollection", "features": features, "properties": { "method": map.provenance.method, "bag": map.provenance.bag } }),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn east_offset_scales_with_cos_latitude() {
        let o = GeodeticOrigin {
            lat_deg: 60.0,
            lon_deg: 0.0,
            heading_deg: 0.0,
        };
        let (lon, lat) = o.to_lon_lat([1000.0, 0.0]);
        // At 60° a degree of longitude is about 55.8 km.
        assert!((lon - 1000.0 / 55_800.0).abs() < 2e-4, "{lon}");
        assert!((lat - 60.0).abs() < 1e-12);
    }

    #[test]
    fn a_curved_row_is_drawn_along_its_bow() {
        let mut map = BlockMap::straight_rows(&[0.0, 5.0], 0.0, 100.0, 0.05);
        map.rows[1].bow_m = 0.8;
        let o = GeodeticOrigin {
            lat_deg: 0.0,
            lon_deg: 0.0,
            heading_deg: 0.0,
        };
        let g = to_geojson(&map, &o).unwrap();
        let rows: Vec<&Value> = g["features"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|f| f["properties"]["kind"] == "row")
            .collect();
        let coords = |f: &Value| f["geometry"]["coordinates"].as_array().unwrap().len();
        assert_eq!(coords(rows[0]), 2, "a straight row is its two posts");
        assert!(rows[0]["properties"].get("bow_m").is_none());
        assert_eq!(coords(rows[1]), CURVED_ROW_SEGMENTS + 1);
        assert_eq!(rows[1]["properties"]["bow_m"], 0.8);
        // The middle point stands the bow to the left of the chord (north, at heading 0).
        let mid = &rows[1]["geometry"]["coordinates"][CURVED_ROW_SEGMENTS / 2];
        let (_, lat5) = o.to_lon_lat([50.0, 5.0]);
        let (_, lat58) = o.to_lon_lat([50.0, 5.8]);
        let lat = mid[1].as_f64().unwrap();
        assert!((lat - lat58).abs() < 1e-3 * (lat58 - lat5), "{mid}");
    }

    #[test]
    fn bad_origin_is_refused() {
        let map: BlockMap = serde_json::from_value(json!({
            "format": "orchard-block-map", "version": 1,
            "block_frame": { "origin_odom_m": [0.0, 0.0], "heading_odom_rad": 0.0, "origin_landmark": null },
            "landmarks": [], "rows": [],
            "provenance": { "bag": "x", "method": "paper", "software": "t" }
        }))
        .unwrap();
        let o = GeodeticOrigin {
            lat_deg: 95.0,
            lon_deg: 0.0,
            heading_deg: 0.0,
        };
        assert!(matches!(
            to_geojson(&map, &o),
            Err(GeoJsonError::BadOrigin { .. })
        ));
    }
}

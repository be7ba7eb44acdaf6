//! Value checks of a parsed world file: ranges, orderings and contradictions, each reported
//! with its dotted key.

use crate::config::{MissingLandmark, ObstacleKind, WorldConfig};
use crate::error::WorldError;

fn positive(key: &str, v: f64) -> Result<(), WorldError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(WorldError::invalid(
            key,
            "a finite number > 0",
            v.to_string(),
        ))
    }
}

fn nonneg(key: &str, v: f64) -> Result<(), WorldError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(WorldError::invalid(
            key,
            "a finite number >= 0",
            v.to_string(),
        ))
    }
}

fn finite(key: &str, v: f64) -> Result<(), WorldError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(WorldError::invalid(key, "a finite number", v.to_string()))
    }
}

fn range(key: &str, r: [f64; 2], positive_only: bool) -> Result<(), WorldError> {
    let ok = r[0].is_finite() && r[1].is_finite() && r[0] <= r[1] && (!positive_only || r[0] > 0.0);
    if ok {
        Ok(())
    } else {
        Err(WorldError::invalid(
            key,
            "[low, high] with low <= high (and low > 0)",
            format!("{r:?}"),
        ))
    }
}

/// Checks every value of `c`; returns the first problem found.
pub fn validate(c: &WorldConfig) -> Result<(), WorldError> {
    let b = &c.block;
    if !(1..=200).contains(&b.rows) {
        return Err(WorldError::invalid(
            "block.rows",
            "between 1 and 200 rows",
            b.rows.to_string(),
        ));
    }
    positive("block.row_length_m", b.row_length_m)?;
    if b.row_length_m > 2000.0 {
        return Err(WorldError::invalid(
            "block.row_length_m",
            "at most 2000 m",
            b.row_length_m.to_string(),
        ));
    }
    positive("block.row_spacing_m", b.row_spacing_m)?;
    positive("block.tree_spacing_m", b.tree_spacing_m)?;
    positive("block.headland_m", b.headland_m)?;
    nonneg("block.side_margin_m", b.side_margin_m)?;
    nonneg("block.post_offset_m", b.post_offset_m)?;
    finite("block.heading_deg", b.heading_deg)?;
    finite("block.origin_m[0]", b.origin_m[0])?;
    finite("block.origin_m[1]", b.origin_m[1])?;
    for (key, offsets) in [
        ("block.row_start_offsets_m", &b.row_start_offsets_m),
        ("block.row_end_offsets_m", &b.row_end_offsets_m),
    ] {
        if !offsets.is_empty() && offsets.len() != b.rows {
            return Err(WorldError::invalid(
                key,
                format!("no offsets or one per row ({} rows)", b.rows),
                format!("{} offsets", offsets.len()),
            ));
        }
        for (i, o) in offsets.iter().enumerate() {
            finite(&format!("{key}[{i}]"), *o)?;
        }
    }
    if !b.row_bow_m.is_finite() || b.row_bow_m.abs() > 0.25 * b.row_spacing_m {
        return Err(WorldError::invalid(
            "block.row_bow_m",
            format!(
                "a bow within a quarter of the row spacing (±{} m)",
                0.25 * b.row_spacing_m
            ),
            b.row_bow_m.to_string(),
        ));
    }
    for row in 0..b.rows {
        let length = b.last_tree_x(row) - b.first_tree_x(row);
        if length < 2.0 * b.tree_spacing_m {
            return Err(WorldError::invalid(
                format!("block.row_start_offsets_m[{row}]"),
                format!(
                    "row {row} at least two tree spacings long ({} m) with its end offsets",
                    2.0 * b.tree_spacing_m
                ),
                format!("{length} m"),
            ));
        }
    }

    let t = &c.terrain;
    for (k, v) in [
        ("terrain.slope_along_deg", t.slope_along_deg),
        ("terrain.slope_across_deg", t.slope_across_deg),
    ] {
        if !v.is_finite() || v.abs() >= 30.0 {
            return Err(WorldError::invalid(k, "a slope within ±30°", v.to_string()));
        }
    }
    for (i, h) in t.hills.iter().enumerate() {
        positive(&format!("terrain.hills[{i}].radius_m"), h.radius_m)?;
        finite(&format!("terrain.hills[{i}].height_m"), h.height_m)?;
        finite(
            &format!("terrain.hills[{i}].center_m"),
            h.center_m[0] + h.center_m[1],
        )?;
        // Steepest flank of a Gaussian: h/σ·e^{-1/2}; keep it drivable (< 35°).
        let steepest = (h.height_m.abs() / h.radius_m * (-0.5f64).exp())
            .atan()
            .to_degrees();
        if steepest > 35.0 {
            return Err(WorldError::invalid(
                format!("terrain.hills[{i}]"),
                "a hill whose steepest flank is under 35° (height/radius <= 1.15)",
                format!("{steepest:.1}° flank"),
            ));
        }
    }
    nonneg("terrain.roughness_m", t.roughness_m)?;
    if t.roughness_m > 0.3 {
        return Err(WorldError::invalid(
            "terrain.roughness_m",
            "at most 0.3 m",
            t.roughness_m.to_string(),
        ));
    }
    positive("terrain.roughness_wavelength_m", t.roughness_wavelength_m)?;

    let l = &c.landmarks;
    positive("landmarks.tape_height_m", l.tape_height_m)?;
    positive("landmarks.tape_band_m", l.tape_band_m)?;
    positive("landmarks.post_radius_m", l.post_radius_m)?;
    positive("landmarks.post_height_m", l.post_height_m)?;
    if l.tape_height_m + 0.5 * l.tape_band_m > l.post_height_m {
        return Err(WorldError::invalid(
            "landmarks.tape_height_m",
            format!("a tape band below the post top ({} m)", l.post_height_m),
            format!("band up to {} m", l.tape_height_m + 0.5 * l.tape_band_m),
        ));
    }
    if l.tape_height_m - 0.5 * l.tape_band_m < 0.0 {
        return Err(WorldError::invalid(
            "landmarks.tape_band_m",
            "a band that stays above the ground",
            l.tape_band_m.to_string(),
        ));
    }
    positive("landmarks.corner_offset_m", l.corner_offset_m)?;
    if l.corner_landmarks && l.corner_offset_m + 0.5 > b.side_margin_m {
        return Err(WorldError::invalid(
            "landmarks.corner_offset_m",
            format!(
                "corner landmarks inside the side margin (<= block.side_margin_m - 0.5 = {} m)",
                b.side_margin_m - 0.5
            ),
            l.corner_offset_m.to_string(),
        ));
    }
    for (i, r) in l.extra_reflectors.iter().enumerate() {
        positive(
            &format!("landmarks.extra_reflectors[{i}].radius_m"),
            r.radius_m,
        )?;
        range(
            &format!("landmarks.extra_reflectors[{i}].height_m"),
            r.height_m,
            false,
        )?;
        finite(
            &format!("landmarks.extra_reflectors[{i}].position_m"),
            r.position_m[0] + r.position_m[1],
        )?;
    }

    let n_landmarks = 2 * b.rows + if l.corner_landmarks { 4 } else { 0 };
    for (i, m) in l.missing.iter().enumerate() {
        let key = format!("landmarks.missing[{i}]");
        match m {
            MissingLandmark::Id(id) if *id >= n_landmarks => {
                return Err(WorldError::invalid(
                    key,
                    format!("the id of a landmark of this world (0..{n_landmarks})"),
                    id.to_string(),
                ));
            }
            MissingLandmark::RowEnd { row, .. } if *row >= b.rows => {
                return Err(WorldError::invalid(
                    format!("{key}.row"),
                    format!("a row of this block (0..{})", b.rows),
                    row.to_string(),
                ));
            }
            _ => {}
        }
        if l.missing[..i].contains(m) {
            return Err(WorldError::invalid(
                key,
                "each missing landmark once",
                format!("{m:?} again"),
            ));
        }
    }
    let width = (b.rows as f64 - 1.0) * b.row_spacing_m;
    let (x_lo, x_hi) = b.x_extent();
    let (y_lo, y_hi) = (-b.side_margin_m, width + b.side_margin_m);
    for (i, o) in c.obstacles.iter().enumerate() {
        let key = |k: &str| format!("obstacles[{i}].{k}");
        finite(&key("position_m"), o.position_m[0] + o.position_m[1])?;
        let [x, y] = o.position_m;
        if !(x_lo..=x_hi).contains(&x) || !(y_lo..=y_hi).contains(&y) {
            return Err(WorldError::invalid(
                key("position_m"),
                format!("a point of the block (x in [{x_lo}, {x_hi}], y in [{y_lo}, {y_hi}] m)"),
                format!("{:?}", o.position_m),
            ));
        }
        finite(&key("heading_deg"), o.heading_deg)?;
        if let Some(h) = o.height_m {
            positive(&key("height_m"), h)?;
        }
        match (o.kind, o.radius_m, o.size_m) {
            (ObstacleKind::Person, _, Some(_)) => {
                return Err(WorldError::invalid(
                    key("size_m"),
                    "no size for a person (radius_m sets it)",
                    "a size",
                ))
            }
            (ObstacleKind::Bin | ObstacleKind::FallenPost, Some(_), _) => {
                return Err(WorldError::invalid(
                    key("radius_m"),
                    "no radius for a box kind (size_m sets it)",
                    "a radius",
                ));
            }
            (_, Some(r), _) => positive(&key("radius_m"), r)?,
            (_, _, Some([a, w])) => {
                positive(&key("size_m[0]"), a)?;
                positive(&key("size_m[1]"), w)?;
            }
            _ => {}
        }
    }

    let tr = &c.trees;
    range("trees.trunk_radius_m", tr.trunk_radius_m, true)?;
    range("trees.canopy_height_m", tr.canopy_height_m, true)?;
    range("trees.canopy_radius_m", tr.canopy_radius_m, true)?;
    range("trees.lowest_branch_m", tr.lowest_branch_m, false)?;
    if tr.lowest_branch_m[1] >= tr.canopy_height_m[0] {
        return Err(WorldError::invalid(
            "trees.lowest_branch_m",
            format!(
                "branches starting below the lowest canopy top ({} m)",
                tr.canopy_height_m[0]
            ),
            format!("{:?}", tr.lowest_branch_m),
        ));
    }
    if tr.trunk_radius_m[1] >= tr.canopy_radius_m[0] {
        return Err(WorldError::invalid(
            "trees.trunk_radius_m",
            "trunks thinner than the canopy",
            format!("{:?}", tr.trunk_radius_m),
        ));
    }
    if 2.0 * tr.trunk_radius_m[1] + 0.02 > b.tree_spacing_m {
        return Err(WorldError::invalid(
            "block.tree_spacing_m",
            "room between trunks (> 2 × max trunk radius)",
            b.tree_spacing_m.to_string(),
        ));
    }
    nonneg("trees.canopy_density_per_m", tr.canopy_density_per_m)?;
    if !(0.0..1.0).contains(&tr.missing_fraction) {
        return Err(WorldError::invalid(
            "trees.missing_fraction",
            "a fraction in [0, 1)",
            tr.missing_fraction.to_string(),
        ));
    }
    nonneg("trees.position_jitter_m", tr.position_jitter_m)?;

    let v = &c.vehicle;
    positive("vehicle.wheelbase_m", v.wheelbase_m)?;
    if !(v.max_steer_deg > 1.0 && v.max_steer_deg < 60.0) {
        return Err(WorldError::invalid(
            "vehicle.max_steer_deg",
            "an angle in (1°, 60°)",
            v.max_steer_deg.to_string(),
        ));
    }
    positive("vehicle.max_steer_rate_deg_s", v.max_steer_rate_deg_s)?;
    positive("vehicle.max_speed_mps", v.max_speed_mps)?;
    positive("vehicle.max_accel_mps2", v.max_accel_mps2)?;
    positive("vehicle.wheel_radius_m", v.wheel_radius_m)?;
    positive("vehicle.width_m", v.width_m)?;
    positive("vehicle.length_m", v.length_m)?;
    nonneg("vehicle.front_overhang_m", v.front_overhang_m)?;
    if v.front_overhang_m > v.length_m {
        return Err(WorldError::invalid(
            "vehicle.front_overhang_m",
            format!("at most vehicle.length_m ({})", v.length_m),
            v.front_overhang_m.to_string(),
        ));
    }
    for (i, x) in v
        .lidar_mount
        .xyz_m
        .iter()
        .chain(v.lidar_mount.rpy_deg.iter())
        .enumerate()
    {
        finite(&format!("vehicle.lidar_mount[{i}]"), *x)?;
    }
    if v.lidar_mount.xyz_m[2] <= 0.05 {
        return Err(WorldError::invalid(
            "vehicle.lidar_mount.xyz_m[2]",
            "a lidar above the ground (> 0.05 m)",
            v.lidar_mount.xyz_m[2].to_string(),
        ));
    }
    if v.width_m + 0.2 > b.row_spacing_m {
        return Err(WorldError::invalid(
            "block.row_spacing_m",
            format!(
                "rows wider than the vehicle (vehicle.width_m {} + 0.2 m)",
                v.width_m
            ),
            b.row_spacing_m.to_string(),
        ));
    }
    Ok(())
}

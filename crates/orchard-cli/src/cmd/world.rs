//! `orchard world`: describe a world (built-in or TOML) after validating it.

use anyhow::Context;

/// Arguments of `orchard world`.
#[derive(clap::Args)]
pub struct Args {
    /// Built-in world name (flat, steep, narrow) or a world TOML file.
    world: String,
    /// Print the fully resolved world file (every key with its value) instead of a summary.
    #[arg(long)]
    toml: bool,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Runs `orchard world`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let world = orchard_world::load(&a.world, None)
        .with_context(|| format!("loading world {:?}", a.world))?;
    let c = &world.config;
    if a.toml {
        print!("{}", toml_text(&world)?);
        return Ok(());
    }
    let r = world.min_turning_radius();
    if a.json {
        let v = serde_json::json!({
            "name": c.name, "seed": c.seed, "rows": c.block.rows, "row_length_m": c.block.row_length_m,
            "row_spacing_m": c.block.row_spacing_m, "headland_m": c.block.headland_m, "turning_radius_m": r,
            "trees": world.trees.len(), "landmarks": world.landmarks.len(), "reflectors": world.reflectors.len(),
            "noise": world.noise,
            "row_start_offsets_m": c.block.row_start_offsets_m, "row_end_offsets_m": c.block.row_end_offsets_m,
            "row_bow_m": c.block.row_bow_m,
        });
        println!("{v}");
        return Ok(());
    }
    println!("world      {} (seed {})", c.name, c.seed);
    println!(
        "block      {} rows × {:.1} m, W = {:.2} m, S = {:.2} m, heading {:.1}°",
        c.block.rows,
        c.block.row_length_m,
        c.block.row_spacing_m,
        c.block.headland_m,
        c.block.heading_deg
    );
    if let Some(rows) = row_shape(&c.block) {
        println!("rows       {rows}");
    }
    println!(
        "vehicle    L = {:.2} m, α_max = {:.1}°, R = {:.2} m",
        c.vehicle.wheelbase_m, c.vehicle.max_steer_deg, r
    );
    println!(
        "scene      {} trees, {} landmarks, {} false reflectors",
        world.trees.len(),
        world.landmarks.len(),
        world.reflectors.len()
    );
    println!("noise      profile {:?}", c.noise.profile);
    Ok(())
}

/// The rows' shape when they are not straight rows of one length: ragged ends, bow.
fn row_shape(b: &orchard_world::config::BlockConfig) -> Option<String> {
    let range = |v: &[f64]| {
        if v.is_empty() {
            return None;
        }
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo != 0.0 || hi != 0.0).then(|| format!("{lo:+.2} to {hi:+.2} m"))
    };
    let mut parts = Vec::new();
    if let Some(r) = range(&b.row_start_offsets_m) {
        parts.push(format!("start ends out by {r}"));
    }
    if let Some(r) = range(&b.row_end_offsets_m) {
        parts.push(format!("far ends out by {r}"));
    }
    if b.row_bow_m != 0.0 {
        parts.push(format!("bowing {:+.2} m at the middle", b.row_bow_m));
    }
    (!parts.is_empty()).then(|| parts.join(", "))
}

fn toml_text(world: &orchard_world::World) -> anyhow::Result<String> {
    toml::to_string(&world.config).context("serialising the world")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_names_ragged_ends_and_bows_and_nothing_for_straight_rows() {
        let mut b = orchard_world::config::BlockConfig::default();
        assert_eq!(row_shape(&b), None);
        b.row_end_offsets_m = vec![0.0; b.rows];
        assert_eq!(row_shape(&b), None, "all-zero offsets are straight ends");
        b.row_start_offsets_m = vec![0.0, -0.8, 1.2, 0.0, 0.0, 0.0, 0.0, 0.0];
        b.row_bow_m = 0.3;
        assert_eq!(
            row_shape(&b).as_deref(),
            Some("start ends out by -0.80 to +1.20 m, bowing +0.30 m at the middle")
        );
    }
}

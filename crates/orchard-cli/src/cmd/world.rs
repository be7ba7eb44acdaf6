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

fn toml_text(world: &orchard_world::World) -> anyhow::Result<String> {
    toml::to_string(&world.config).context("serialising the world")
}

//! `orchard plan`: a coverage route over a block map — lane order, the headland turn of each
//! transition (the first paper's Table 1, checked against the vehicle's limits) and the sampled
//! path.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use orchard_io::map::BlockMap;
use orchard_nav::{
    lanes_from_map, plan_coverage, CoverageConfig, RouteSegment, SteeringModel, VehicleParams,
};

/// Arguments of `orchard plan`.
#[derive(clap::Args)]
pub struct Args {
    /// Block map file (from `orchard map`).
    #[arg(long)]
    pub map: PathBuf,
    /// Headland length S beyond the row-end posts (m), both ends.
    #[arg(long = "headland-m")]
    pub headland_m: f64,
    /// Write the route sampled every 0.1 m as CSV (s, x, y, heading, curvature; block frame).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs the command.
pub fn run(a: Args) -> anyhow::Result<()> {
    if !(a.headland_m.is_finite() && a.headland_m > 0.0) {
        anyhow::bail!(
            "--headland-m: expected a positive length in metres, got {}",
            a.headland_m
        );
    }
    let map = BlockMap::read(&a.map)?;
    let lanes = lanes_from_map(&map).with_context(|| format!("{}", a.map.display()))?;
    let vehicle = VehicleParams::orchard_default(SteeringModel::Paper);
    let route = plan_coverage(&lanes, &vehicle, &CoverageConfig::new(a.headland_m))
        .with_context(|| format!("{}: no coverage route", a.map.display()))?;
    let turns: Vec<serde_json::Value> = route
        .segments
        .iter()
        .filter_map(|s| match s {
            RouteSegment::Turn {
                from,
                to,
                side,
                turn,
            } => Some(serde_json::json!({
                "from_lane": from,
                "to_lane": to,
                "headland": format!("{side:?}").to_lowercase(),
                "kind": turn.kind.to_string(),
                "rows_apart": turn.rows_apart,
                "length_m": turn.path.length(),
                "headland_used_m": turn.headland_used_m(),
            })),
            RouteSegment::Row { .. } => None,
        })
        .collect();
    if let Some(out) = &a.out {
        let tmp = out.with_extension("csv.partial");
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(&tmp)
                .with_context(|| format!("cannot create {}", tmp.display()))?,
        );
        writeln!(f, "s_m,x_m,y_m,heading_rad,curvature_per_m")?;
        for p in route.sample(0.1) {
            writeln!(
                f,
                "{:.3},{:.4},{:.4},{:.6},{:.6}",
                p.s, p.position.x, p.position.y, p.heading, p.curvature
            )?;
        }
        f.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        std::fs::rename(&tmp, out).with_context(|| format!("cannot write {}", out.display()))?;
    }
    if a.json {
        let v = serde_json::json!({
            "map": a.map,
            "lanes": lanes.len(),
            "order": route.order,
            "length_m": route.length(),
            "min_turning_radius_m": vehicle.min_turning_radius(),
            "turns": turns,
        });
        println!("{v}");
    } else {
        println!("map          {}", a.map.display());
        println!("lanes        {} (between adjacent tree rows)", lanes.len());
        println!("order        {:?}", route.order);
        println!("length       {:.1} m", route.length());
        println!("radius R     {:.2} m", vehicle.min_turning_radius());
        for t in &turns {
            println!(
                "turn         lane {} -> {} in the {} headland: {}, {:.1} m long, {:.2} m deep",
                t["from_lane"],
                t["to_lane"],
                t["headland"].as_str().unwrap_or("?"),
                t["kind"].as_str().unwrap_or("?"),
                t["length_m"].as_f64().unwrap_or(0.0),
                t["headland_used_m"].as_f64().unwrap_or(0.0)
            );
        }
    }
    Ok(())
}

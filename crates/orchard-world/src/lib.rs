//! Orchard block worlds: the TOML description (`docs/world-format.md`), its validation, the
//! built-in worlds, the terrain and the ray-casting scene the simulator's sensors look at.
//!
//! ```
//! let world = orchard_world::load("flat", None).unwrap();
//! assert_eq!(world.landmarks.len(), 2 * world.config.block.rows);
//! ```
#![warn(missing_docs)]

pub mod appearance;
pub mod builtin;
pub mod config;
pub mod error;
pub mod noise;
pub mod scene;
pub mod terrain;
pub mod validate;
pub mod world;

pub use config::WorldConfig;
pub use error::WorldError;
pub use noise::NoiseParams;
pub use scene::{CastScratch, Hit, Material, Scene};
pub use world::{Landmark, LandmarkKind, Obstacle, ObstacleFootprint, RowEnd, Truth, World};

use std::path::Path;

/// Parses a world from TOML text; `origin` (a path or built-in name) labels errors.
pub fn parse(text: &str, origin: &str) -> Result<WorldConfig, WorldError> {
    toml::from_str(text).map_err(|e| WorldError::Parse {
        origin: origin.to_string(),
        message: e.to_string(),
    })
}

/// Reads a world's TOML text: a built-in name, or else a file path. Returns (text, origin label).
pub fn read_source(name_or_path: &str) -> Result<(String, String), WorldError> {
    if let Some(t) = builtin::builtin_toml(name_or_path) {
        return Ok((t.to_string(), format!("built-in world {name_or_path:?}")));
    }
    let path = Path::new(name_or_path);
    if !path.exists() {
        return Err(WorldError::Unknown {
            name: name_or_path.to_string(),
            builtins: builtin::builtin_names().join(", "),
        });
    }
    let text = std::fs::read_to_string(path).map_err(|source| WorldError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    Ok((text, path.display().to_string()))
}

/// Loads, validates and builds a world by built-in name or TOML path; `seed` overrides the
/// file's seed when given.
pub fn load(name_or_path: &str, seed: Option<u64>) -> Result<World, WorldError> {
    let (text, origin) = read_source(name_or_path)?;
    let mut config = parse(&text, &origin)?;
    if let Some(s) = seed {
        config.seed = s;
    }
    World::build(config)
}

//! A built world: trees, taped end-of-row posts (plus the optional corner landmarks of the
//! paper's "Dealing with Irregular Terrain"), false reflectors, terrain and the ray-casting
//! scene, all generated deterministically from the world file and its seed.

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64Mcg;
use serde::Serialize;

use orchard_core::{Iso2, Vec2, Vec3};

use crate::config::{MissingLandmark, ObstacleKind, PostEnd, WorldConfig};
use crate::error::WorldError;
use crate::noise::NoiseParams;
use crate::scene::{Material, Object, ObjectKind, Scene, Shape};
use crate::terrain::Terrain;
use crate::validate::validate;

/// Margin of terrain sampled beyond the block so rays up to the lidar's range stay on it (m).
const TERRAIN_MARGIN_M: f64 = 32.0;

/// Which end of a row a post stands at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RowEnd {
    /// Block x < 0: the end where the rows start.
    Start,
    /// Block x > row length.
    End,
}

/// What a landmark marks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum LandmarkKind {
    /// The taped post at one end of row `row`.
    RowEnd {
        /// Row index (0 = the row at block y = 0).
        row: usize,
        /// Which end.
        end: RowEnd,
    },
    /// An extra corner landmark beside the end post of row `row`.
    Corner {
        /// The row whose end post it sits beside.
        row: usize,
        /// Which end.
        end: RowEnd,
    },
}

/// A true landmark.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Landmark {
    /// Stable id (0-based, in generation order).
    pub id: usize,
    /// What it marks.
    pub kind: LandmarkKind,
    /// Post axis position, world frame (m).
    pub world: [f64; 2],
    /// Post axis position, block frame (m).
    pub block: [f64; 2],
    /// Height of the tape band's centre, world frame (m).
    pub tape_z: f64,
}

/// A true false reflector.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Reflector {
    /// Free-text kind.
    pub kind: String,
    /// World position (m).
    pub world: [f64; 2],
    /// Block position (m).
    pub block: [f64; 2],
}

/// Plan-view shape of a placed obstacle, world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "shape", rename_all = "snake_case")]
pub enum ObstacleFootprint {
    /// A vertical cylinder.
    Circle {
        /// Axis (m).
        center: [f64; 2],
        /// Radius (m).
        radius: f64,
    },
    /// A box: its corners counter-clockwise (m).
    Box {
        /// Corners.
        corners: [[f64; 2]; 4],
    },
}

/// A placed obstacle (person, bin, fallen post).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Obstacle {
    /// What it is.
    pub kind: ObstacleKind,
    /// Centre, world frame (m).
    pub world: [f64; 2],
    /// Centre, block frame (m).
    pub block: [f64; 2],
    /// Heading of a box's length, world frame (rad).
    pub heading: f64,
    /// Height above the ground (m).
    pub height: f64,
    /// Plan-view shape, world frame.
    pub footprint: ObstacleFootprint,
}

/// A tree.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Tree {
    /// Row index.
    pub row: usize,
    /// Trunk axis, world frame (m).
    pub world: [f64; 2],
    /// Trunk radius (m).
    pub trunk_radius: f64,
    /// Canopy radius (m).
    pub canopy_radius: f64,
    /// Canopy bottom height above the ground (m).
    pub lowest_branch: f64,
    /// Canopy top height above the ground (m).
    pub canopy_top: f64,
}

/// A world ready to simulate.
#[derive(Debug, Clone)]
pub struct World {
    /// The validated configuration it was built from.
    pub config: WorldConfig,
    /// Resolved noise parameters.
    pub noise: NoiseParams,
    /// Block frame → world frame.
    pub block_to_world: Iso2,
    /// Trees.
    pub trees: Vec<Tree>,
    /// Taped posts (landmarks) present in the world; `id`s keep their numbering when some are
    /// missing, so an id equals its index only when none is.
    pub landmarks: Vec<Landmark>,
    /// Landmarks left out by `landmarks.missing` (in no scene, for the record).
    pub missing_landmarks: Vec<Landmark>,
    /// Placed obstacles.
    pub obstacles: Vec<Obstacle>,
    /// False reflectors.
    pub reflectors: Vec<Reflector>,
    /// The ray-casting scene (objects + terrain).
    pub scene: Scene,
}

/// Ground truth stored in every bag: what evaluation compares a map against.
#[derive(Debug, Clone, Serialize)]
pub struct Truth<'a> {
    /// Format version.
    pub version: u32,
    /// World name.
    pub world: &'a str,
    /// Block frame origin and heading in the world frame.
    pub block_frame: BlockFrame,
    /// Landmarks.
    pub landmarks: &'a [Landmark],
    /// False reflectors.
    pub reflectors: &'a [Reflector],
    /// Trees.
    pub trees: &'a [Tree],
    /// Landmarks of the block that are absent from this world.
    #[serde(skip_serializing_if = "<[Landmark]>::is_empty")]
    pub missing_landmarks: &'a [Landmark],
    /// Placed obstacles.
    #[serde(skip_serializing_if = "<[Obstacle]>::is_empty")]
    pub obstacles: &'a [Obstacle],
}

/// Where the block frame sits in the world frame.
#[derive(Debug, Clone, Serialize)]
pub struct BlockFrame {
    /// Origin (m).
    pub origin_m: [f64; 2],
    /// Heading of the block x axis (degrees, ENU).
    pub heading_deg: f64,
}

impl World {
    /// Validates `config` and builds the scene from its seed.
    pub fn build(config: WorldConfig) -> Result<Self, WorldError> {
        validate(&config)?;
        let noise = NoiseParams::from_config(&config.noise)?;
        let b = &config.block;
        let heading = b.heading_deg.to_radians();
        let origin = Vec2::new(b.origin_m[0], b.origin_m[1]);
        let block_to_world = Iso2::new(origin, heading);
        let to_world = |p: Vec2| -> Vec2 { (block_to_world * nalgebra::Point2::from(p)).coords };

        let width = (b.rows as f64 - 1.0) * b.row_spacing_m;
        let (x_lo, x_hi) = b.x_extent();
        let y_lo = -b.side_margin_m;
        let y_hi = width + b.side_margin_m;
        let corners = [
            Vec2::new(x_lo, y_lo),
            Vec2::new(x_hi, y_lo),
            Vec2::new(x_lo, y_hi),
            Vec2::new(x_hi, y_hi),
        ]
        .map(to_world);
        let mut min = corners[0];
        let mut max = corners[0];
        for c in &corners {
            min = min.inf(c);
            max = max.sup(c);
        }
        let margin = Vec2::new(TERRAIN_MARGIN_M, TERRAIN_MARGIN_M);
        let mut rng = Pcg64Mcg::seed_from_u64(config.seed ^ 0x0_5C3E_E000);
        let terrain = Terrain::new(
            &config.terrain,
            origin,
            heading,
            (min - margin, max + margin),
            &mut rng,
        );

        let mut objects = Vec::new();
        let mut trees = Vec::new();
        let tc = &config.trees;
        let jitter = Normal::new(0.0, tc.position_jitter_m.max(1e-12)).map_err(|e| {
            WorldError::invalid(
                "trees.position_jitter_m",
                "a valid deviation",
                e.to_string(),
            )
        })?;
        for row in 0..b.rows {
            let x0 = b.first_tree_x(row);
            let sites = ((b.last_tree_x(row) - x0) / b.tree_spacing_m).floor() as usize + 1;
            for s in 0..sites {
                let missing = rng.random::<f64>() < tc.missing_fraction;
                let jx = jitter.sample(&mut rng);
                let jy = jitter.sample(&mut rng);
                let trunk_radius = rng.random_range(tc.trunk_radius_m[0]..=tc.trunk_radius_m[1]);
                let canopy_radius = rng.random_range(tc.canopy_radius_m[0]..=tc.canopy_radius_m[1]);
                let lowest_branch = rng.random_range(tc.lowest_branch_m[0]..=tc.lowest_branch_m[1]);
                let canopy_top = rng.random_range(tc.canopy_height_m[0]..=tc.canopy_height_m[1]);
                if missing {
                    continue;
                }
                let x = x0 + s as f64 * b.tree_spacing_m;
                let p_block = Vec2::new(
                    x + jx,
                    row as f64 * b.row_spacing_m + b.row_bow_at(row, x) + jy,
                );
                let p = to_world(p_block);
                let ground = terrain.height(p);
                let idx = trees.len();
                objects.push(Object {
                    kind: ObjectKind::Trunk(idx),
                    shape: Shape::Cylinder {
                        center: p,
                        radius: trunk_radius,
                        z0: ground - 0.2,
                        z1: ground + 0.75 * canopy_top,
                        material: Material::Bark,
                        band: None,
                    },
                });
                let half = 0.5 * (canopy_top - lowest_branch);
                objects.push(Object {
                    kind: ObjectKind::Canopy(idx),
                    shape: Shape::Spheroid {
                        center: Vec3::new(p.x, p.y, ground + lowest_branch + half),
                        a: canopy_radius,
                        b: half,
                        density: tc.canopy_density_per_m,
                    },
                });
                trees.push(Tree {
                    row,
                    world: [p.x, p.y],
                    trunk_radius,
                    canopy_radius,
                    lowest_branch,
                    canopy_top,
                });
            }
        }

        let lc = &config.landmarks;
        let mut landmarks = Vec::new();
        let mut missing_landmarks = Vec::new();
        let mut next_id = 0;
        let is_missing = |id: usize, kind: LandmarkKind| {
            lc.missing.iter().any(|m| match (*m, kind) {
                (MissingLandmark::Id(i), _) => i == id,
                (MissingLandmark::RowEnd { row, end }, LandmarkKind::RowEnd { row: r, end: e }) => {
                    row == r
                        && matches!(
                            (end, e),
                            (PostEnd::Start, RowEnd::Start) | (PostEnd::End, RowEnd::End)
                        )
                }
                _ => false,
            })
        };
        let mut add_post = |kind: LandmarkKind, p_block: Vec2, objects: &mut Vec<Object>| {
            let p = to_world(p_block);
            let ground = terrain.height(p);
            let id = next_id;
            next_id += 1;
            let tape_z = ground + lc.tape_height_m;
            let landmark = Landmark {
                id,
                kind,
                world: [p.x, p.y],
                block: [p_block.x, p_block.y],
                tape_z,
            };
            if is_missing(id, kind) {
                missing_landmarks.push(landmark);
                return;
            }
            objects.push(Object {
                kind: ObjectKind::Post(landmarks.len()),
                shape: Shape::Cylinder {
                    center: p,
                    radius: lc.post_radius_m,
                    z0: ground - 0.2,
                    z1: ground + lc.post_height_m,
                    material: Material::Post,
                    band: Some((
                        tape_z - 0.5 * lc.tape_band_m,
                        tape_z + 0.5 * lc.tape_band_m,
                        Material::Tape,
                    )),
                },
            });
            landmarks.push(landmark);
        };
        for row in 0..b.rows {
            let y = row as f64 * b.row_spacing_m;
            add_post(
                LandmarkKind::RowEnd {
                    row,
                    end: RowEnd::Start,
                },
                Vec2::new(b.start_post_x(row), y),
                &mut objects,
            );
            add_post(
                LandmarkKind::RowEnd {
                    row,
                    end: RowEnd::End,
                },
                Vec2::new(b.end_post_x(row), y),
                &mut objects,
            );
        }
        if lc.corner_landmarks {
            let last = b.rows - 1;
            for (row, y) in [(0, -lc.corner_offset_m), (last, width + lc.corner_offset_m)] {
                add_post(
                    LandmarkKind::Corner {
                        row,
                        end: RowEnd::Start,
                    },
                    Vec2::new(b.start_post_x(row), y),
                    &mut objects,
                );
                add_post(
                    LandmarkKind::Corner {
                        row,
                        end: RowEnd::End,
                    },
                    Vec2::new(b.end_post_x(row), y),
                    &mut objects,
                );
            }
        }

        let mut reflectors = Vec::new();
        for (i, r) in lc.extra_reflectors.iter().enumerate() {
            let pb = Vec2::new(r.position_m[0], r.position_m[1]);
            let p = to_world(pb);
            let ground = terrain.height(p);
            objects.push(Object {
                kind: ObjectKind::Reflector(i),
                shape: Shape::Cylinder {
                    center: p,
                    radius: r.radius_m,
                    z0: ground - 0.2,
                    z1: ground + r.height_m[1],
                    material: Material::Post,
                    band: Some((
                        ground + r.height_m[0],
                        ground + r.height_m[1],
                        Material::FalseReflector,
                    )),
                },
            });
            reflectors.push(Reflector {
                kind: r.kind.clone(),
                world: [p.x, p.y],
                block: [pb.x, pb.y],
            });
        }

        let mut obstacles = Vec::new();
        for (i, o) in config.obstacles.iter().enumerate() {
            let pb = Vec2::new(o.position_m[0], o.position_m[1]);
            let p = to_world(pb);
            let ground = terrain.height(p);
            let heading = orchard_core::wrap_angle(heading + o.heading_deg.to_radians());
            let height = o.height_m.unwrap_or(o.kind.default_height_m());
            let (shape, footprint) = match (
                o.radius_m.or(o.kind.default_radius_m()),
                o.size_m.or(o.kind.default_size_m()),
            ) {
                (Some(radius), _) => (
                    Shape::Cylinder {
                        center: p,
                        radius,
                        z0: ground - 0.2,
                        z1: ground + height,
                        material: Material::Clothing,
                        band: None,
                    },
                    ObstacleFootprint::Circle {
                        center: [p.x, p.y],
                        radius,
                    },
                ),
                (None, size) => {
                    let [len, wid] = size.unwrap_or([1.0, 1.0]);
                    let material = if o.kind == ObstacleKind::Bin {
                        Material::Plastic
                    } else {
                        Material::Post
                    };
                    let (along, across) = (
                        Vec2::new(heading.cos(), heading.sin()) * (0.5 * len),
                        Vec2::new(-heading.sin(), heading.cos()) * (0.5 * wid),
                    );
                    let corners = [
                        p - along - across,
                        p + along - across,
                        p + along + across,
                        p - along + across,
                    ]
                    .map(|c| [c.x, c.y]);
                    (
                        Shape::Box {
                            center: p,
                            half: [0.5 * len, 0.5 * wid],
                            heading,
                            z0: ground - 0.2,
                            z1: ground + height,
                            material,
                        },
                        ObstacleFootprint::Box { corners },
                    )
                }
            };
            objects.push(Object {
                kind: ObjectKind::Obstacle(i),
                shape,
            });
            obstacles.push(Obstacle {
                kind: o.kind,
                world: [p.x, p.y],
                block: [pb.x, pb.y],
                heading,
                height,
                footprint,
            });
        }

        let one = Vec2::new(1.0, 1.0);
        let scene = Scene::new(objects, terrain, (min - one, max + one));
        Ok(World {
            config,
            noise,
            block_to_world,
            trees,
            landmarks,
            missing_landmarks,
            obstacles,
            reflectors,
            scene,
        })
    }

    /// Minimum turning radius R = L / α_max (the paper's θ̇ = α·v/L model) (m).
    pub fn min_turning_radius(&self) -> f64 {
        self.config.vehicle.wheelbase_m / self.config.vehicle.max_steer_deg.to_radians()
    }

    /// World position of the taped post at end `end` of row `row`, the posts left out of the
    /// block (`missing_landmarks`) included; `None` if the row has no such post.
    pub fn row_end_post(&self, row: usize, end: RowEnd) -> Option<Vec2> {
        self.landmarks
            .iter()
            .chain(&self.missing_landmarks)
            .find(|l| matches!(l.kind, LandmarkKind::RowEnd { row: r, end: e } if r == row && e == end))
            .map(|l| Vec2::from(l.world))
    }

    /// Block-frame point → world frame.
    pub fn to_world(&self, p_block: Vec2) -> Vec2 {
        (self.block_to_world * nalgebra::Point2::from(p_block)).coords
    }

    /// World-frame point → block frame.
    pub fn to_block(&self, p_world: Vec2) -> Vec2 {
        (self.block_to_world.inverse() * nalgebra::Point2::from(p_world)).coords
    }

    /// Ground truth for evaluation (serialised as JSON into bags).
    pub fn truth(&self) -> Truth<'_> {
        Truth {
            version: 1,
            world: &self.config.name,
            block_frame: BlockFrame {
                origin_m: self.config.block.origin_m,
                heading_deg: self.config.block.heading_deg,
            },
            landmarks: &self.landmarks,
            reflectors: &self.reflectors,
            trees: &self.trees,
            missing_landmarks: &self.missing_landmarks,
            obstacles: &self.obstacles,
        }
    }
}

//! The world file schema: every key of `docs/world-format.md`, with its default.
//!
//! Unknown keys are rejected (`deny_unknown_fields`), so a typo never silently falls back to a
//! default. Value checks that serde cannot express live in [`crate::validate`].

use serde::{Deserialize, Serialize};

/// A whole world file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// Human-readable name, reported in bags and maps.
    pub name: String,
    /// Seed of every random draw that builds the scene and drives the simulation.
    pub seed: u64,
    /// Block layout.
    pub block: BlockConfig,
    /// Ground shape.
    pub terrain: TerrainConfig,
    /// Retro-reflective landmarks and false reflectors.
    pub landmarks: LandmarkConfig,
    /// Tree geometry distributions.
    pub trees: TreeConfig,
    /// Vehicle geometry and limits.
    pub vehicle: VehicleConfig,
    /// Sensor and slip noise.
    pub noise: NoiseConfig,
    /// Things placed in the block for safety tests: people, bins, fallen posts.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub obstacles: Vec<ObstacleConfig>,
}

/// `[block]`: the rows, in the block frame (x along the rows, y across, origin at the first
/// tree of the first row).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BlockConfig {
    /// Number of tree rows.
    pub rows: usize,
    /// Length of a row from first to last tree (m).
    pub row_length_m: f64,
    /// Row spacing W, centre to centre (m).
    pub row_spacing_m: f64,
    /// Spacing of trees along a row (m).
    pub tree_spacing_m: f64,
    /// Headland length S: free space beyond the end-of-row posts (m).
    pub headland_m: f64,
    /// Free space beyond the outer rows (m).
    pub side_margin_m: f64,
    /// Distance from the last tree of a row to its end post (m).
    pub post_offset_m: f64,
    /// Row direction, ENU, degrees counter-clockwise from east.
    pub heading_deg: f64,
    /// Block-frame origin in the world (ENU) frame (m).
    pub origin_m: [f64; 2],
    /// Ragged start ends: how much further out (m, towards −x; negative: shorter) each row's
    /// first tree and start post stand than x = 0. Empty, or one value per row.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub row_start_offsets_m: Vec<f64>,
    /// Ragged far ends: how much further out (m, towards +x) each row's last tree and end post
    /// stand than x = `row_length_m`. Empty, or one value per row.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub row_end_offsets_m: Vec<f64>,
    /// Curved rows (contour plantings): how far every row bows across, towards +y, at its
    /// middle (m), on a parabola through its two end posts.
    #[serde(skip_serializing_if = "is_zero")]
    pub row_bow_m: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl BlockConfig {
    /// How far row `row`'s start end stands out beyond x = 0 (m).
    pub fn row_start_offset(&self, row: usize) -> f64 {
        self.row_start_offsets_m.get(row).copied().unwrap_or(0.0)
    }

    /// How far row `row`'s far end stands out beyond x = `row_length_m` (m).
    pub fn row_end_offset(&self, row: usize) -> f64 {
        self.row_end_offsets_m.get(row).copied().unwrap_or(0.0)
    }

    /// Block-frame x of row `row`'s first tree (m).
    pub fn first_tree_x(&self, row: usize) -> f64 {
        -self.row_start_offset(row)
    }

    /// Block-frame x of row `row`'s last tree (m).
    pub fn last_tree_x(&self, row: usize) -> f64 {
        self.row_length_m + self.row_end_offset(row)
    }

    /// Block-frame x of row `row`'s start post (m).
    pub fn start_post_x(&self, row: usize) -> f64 {
        self.first_tree_x(row) - self.post_offset_m
    }

    /// Block-frame x of row `row`'s end post (m).
    pub fn end_post_x(&self, row: usize) -> f64 {
        self.last_tree_x(row) + self.post_offset_m
    }

    /// The outermost start post's x (m): the start headland begins there.
    pub fn outer_start_post_x(&self) -> f64 {
        (0..self.rows)
            .map(|r| self.start_post_x(r))
            .fold(-self.post_offset_m, f64::min)
    }

    /// The outermost end post's x (m): the end headland begins there.
    pub fn outer_end_post_x(&self) -> f64 {
        (0..self.rows)
            .map(|r| self.end_post_x(r))
            .fold(self.row_length_m + self.post_offset_m, f64::max)
    }

    /// How far row `row` stands off its straight line y = row·W at block x `x` (m): the bow's
    /// parabola, zero at the row's end posts and `row_bow_m` halfway between them.
    pub fn row_bow_at(&self, row: usize, x: f64) -> f64 {
        if self.row_bow_m == 0.0 {
            return 0.0;
        }
        let (a, b) = (self.start_post_x(row), self.end_post_x(row));
        let u = (2.0 * x - a - b) / (b - a);
        self.row_bow_m * (1.0 - u * u)
    }

    /// The block's extent along the rows, headlands included: `(x_lo, x_hi)` (m).
    pub fn x_extent(&self) -> (f64, f64) {
        (
            self.outer_start_post_x() - self.headland_m,
            self.outer_end_post_x() + self.headland_m,
        )
    }
}

/// A Gaussian bump on the terrain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HillConfig {
    /// Centre in the block frame (m).
    pub center_m: [f64; 2],
    /// Standard deviation of the Gaussian (m).
    pub radius_m: f64,
    /// Peak height; negative for a hollow (m).
    pub height_m: f64,
}

/// `[terrain]`: a tilted plane plus hills plus smooth roughness.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TerrainConfig {
    /// Slope along the rows (degrees; positive rises with block x).
    pub slope_along_deg: f64,
    /// Slope across the rows (degrees; positive rises with block y).
    pub slope_across_deg: f64,
    /// Gaussian hills and hollows.
    pub hills: Vec<HillConfig>,
    /// Amplitude (standard deviation) of the smooth ground roughness (m).
    pub roughness_m: f64,
    /// Dominant wavelength of the roughness (m).
    pub roughness_wavelength_m: f64,
}

/// An extra reflector that is not an end-of-row post (a sign, a worker's vest): a false landmark.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReflectorConfig {
    /// What it is (free text: `sign`, `vest`, ...).
    #[serde(default = "default_reflector_kind")]
    pub kind: String,
    /// Position in the block frame (m).
    pub position_m: [f64; 2],
    /// Radius of the reflecting cylinder (m).
    #[serde(default = "default_reflector_radius")]
    pub radius_m: f64,
    /// Height band of the reflecting surface above the ground, `[low, high]` (m).
    #[serde(default = "default_reflector_band")]
    pub height_m: [f64; 2],
}

fn default_reflector_kind() -> String {
    "sign".into()
}
fn default_reflector_radius() -> f64 {
    0.25
}
fn default_reflector_band() -> [f64; 2] {
    [0.3, 1.2]
}

/// `[landmarks]`: the taped end-of-row posts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LandmarkConfig {
    /// Height of the tape band's centre above the ground (m).
    pub tape_height_m: f64,
    /// Vertical extent of the tape band (m).
    pub tape_band_m: f64,
    /// Post radius (m).
    pub post_radius_m: f64,
    /// Post height above the ground (m).
    pub post_height_m: f64,
    /// Add the four extra corner landmarks of the paper's "Dealing with Irregular Terrain".
    pub corner_landmarks: bool,
    /// Distance of each corner landmark from its closest end post, across the rows (m).
    pub corner_offset_m: f64,
    /// False reflectors.
    pub extra_reflectors: Vec<ReflectorConfig>,
    /// Posts absent from this world (knocked down since the block was mapped), by landmark id
    /// or by row end; every other landmark keeps its id.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub missing: Vec<MissingLandmark>,
}

/// A landmark left out of the world: its id, or the row-end post `{ row, end }`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum MissingLandmark {
    /// The landmark with this id (as the world numbers them with none missing).
    Id(usize),
    /// The end-of-row post at one end of a row.
    RowEnd {
        /// Row index (0 = the row at block y = 0).
        row: usize,
        /// `"start"` or `"end"`.
        end: PostEnd,
    },
}

/// Which end of a row, in a world file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PostEnd {
    /// Block x < 0.
    Start,
    /// Block x > row length.
    End,
}

/// What a placed obstacle is; each kind has its default size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleKind {
    /// A standing person: a vertical cylinder, radius 0.25 m, 1.75 m tall.
    Person,
    /// A fruit bin: a box 1.2 × 1.2 m, 0.8 m tall.
    Bin,
    /// A post lying on the ground: a box 2.2 × 0.1 m, 0.1 m tall.
    FallenPost,
}

impl ObstacleKind {
    /// Plan-view size of a box kind, (length along its heading, width) (m); `None` for a person.
    pub fn default_size_m(self) -> Option<[f64; 2]> {
        match self {
            ObstacleKind::Person => None,
            ObstacleKind::Bin => Some([1.2, 1.2]),
            ObstacleKind::FallenPost => Some([2.2, 0.1]),
        }
    }
    /// Default radius of a cylinder kind (m); `None` for a box.
    pub fn default_radius_m(self) -> Option<f64> {
        match self {
            ObstacleKind::Person => Some(0.25),
            _ => None,
        }
    }
    /// Default height (m).
    pub fn default_height_m(self) -> f64 {
        match self {
            ObstacleKind::Person => 1.75,
            ObstacleKind::Bin => 0.8,
            ObstacleKind::FallenPost => 0.1,
        }
    }
}

/// `[[obstacles]]`: one placed obstacle, in the block frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleConfig {
    /// What it is.
    pub kind: ObstacleKind,
    /// Centre in the block frame (m).
    pub position_m: [f64; 2],
    /// Heading of a box's length, degrees counter-clockwise from the block x axis.
    #[serde(default)]
    pub heading_deg: f64,
    /// Radius of a person (m); the kind's default when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius_m: Option<f64>,
    /// Size of a box, `[length, width]` (m); the kind's default when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size_m: Option<[f64; 2]>,
    /// Height (m); the kind's default when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height_m: Option<f64>,
}

/// `[trees]`: distributions of tree geometry; each `[lo, hi]` is sampled uniformly per tree.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TreeConfig {
    /// Trunk radius range (m).
    pub trunk_radius_m: [f64; 2],
    /// Canopy top height range (m).
    pub canopy_height_m: [f64; 2],
    /// Canopy radius range (m).
    pub canopy_radius_m: [f64; 2],
    /// Lowest-branch (canopy bottom) height range (m).
    pub lowest_branch_m: [f64; 2],
    /// Canopy density: extinction coefficient of a laser in foliage (1/m); higher is denser.
    pub canopy_density_per_m: f64,
    /// Fraction of tree sites left empty.
    pub missing_fraction: f64,
    /// Standard deviation of each trunk's position about its nominal site (m).
    pub position_jitter_m: f64,
}

/// A sensor mount pose on the vehicle, relative to `base_link`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MountConfig {
    /// Translation (m).
    pub xyz_m: [f64; 3],
    /// Roll, pitch, yaw (degrees).
    #[serde(default)]
    pub rpy_deg: [f64; 3],
}

/// `[vehicle]`: geometry and limits of the Ackermann vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleConfig {
    /// Distance between front and rear axles L (m).
    pub wheelbase_m: f64,
    /// Maximum steering angle (degrees); sets the minimum turning radius R = L / α_max.
    pub max_steer_deg: f64,
    /// Steering rate limit (degrees per second).
    pub max_steer_rate_deg_s: f64,
    /// Maximum speed (m/s).
    pub max_speed_mps: f64,
    /// Acceleration limit (m/s²).
    pub max_accel_mps2: f64,
    /// Nominal drive-wheel radius (m).
    pub wheel_radius_m: f64,
    /// Overall width (m).
    pub width_m: f64,
    /// Overall length (m).
    pub length_m: f64,
    /// Distance from the rear axle to the front bumper (m).
    pub front_overhang_m: f64,
    /// Lidar motor base mount.
    pub lidar_mount: MountConfig,
    /// RGB-D camera body frame (`camera_link`, REP-103 axes: x forward).
    pub camera_mount: MountConfig,
}

/// `[noise]`: a named profile plus optional per-parameter overrides (each a field of
/// [`crate::NoiseParams`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    /// Base profile: `none`, `nominal` or `slippery`.
    pub profile: String,
    /// See [`crate::NoiseParams::wheel_radius_scale_error`].
    pub wheel_radius_scale_error: Option<f64>,
    /// See [`crate::NoiseParams::steer_offset_deg`].
    pub steer_offset_deg: Option<f64>,
    /// See [`crate::NoiseParams::wheel_ticks_per_rev`].
    pub wheel_ticks_per_rev: Option<u32>,
    /// See [`crate::NoiseParams::steer_resolution_deg`].
    pub steer_resolution_deg: Option<f64>,
    /// See [`crate::NoiseParams::steer_noise_deg`].
    pub steer_noise_deg: Option<f64>,
    /// See [`crate::NoiseParams::slip_long_base`].
    pub slip_long_base: Option<f64>,
    /// See [`crate::NoiseParams::slip_long_per_grade`].
    pub slip_long_per_grade: Option<f64>,
    /// See [`crate::NoiseParams::slip_lat_per_grade`].
    pub slip_lat_per_grade: Option<f64>,
    /// See [`crate::NoiseParams::slip_yaw_per_lat_accel`].
    pub slip_yaw_per_lat_accel: Option<f64>,
    /// See [`crate::NoiseParams::slip_noise`].
    pub slip_noise: Option<f64>,
    /// See [`crate::NoiseParams::lidar_range_std_m`].
    pub lidar_range_std_m: Option<f64>,
    /// See [`crate::NoiseParams::lidar_dropout`].
    pub lidar_dropout: Option<f64>,
    /// See [`crate::NoiseParams::lidar_spurious`].
    pub lidar_spurious: Option<f64>,
    /// See [`crate::NoiseParams::motor_speed_ripple`].
    pub motor_speed_ripple: Option<f64>,
    /// See [`crate::NoiseParams::driver_lateral_std_m`].
    pub driver_lateral_std_m: Option<f64>,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            name: "custom".into(),
            seed: 1,
            block: BlockConfig::default(),
            terrain: TerrainConfig::default(),
            landmarks: LandmarkConfig::default(),
            trees: TreeConfig::default(),
            vehicle: VehicleConfig::default(),
            noise: NoiseConfig::default(),
            obstacles: Vec::new(),
        }
    }
}

impl Default for BlockConfig {
    fn default() -> Self {
        BlockConfig {
            rows: 8,
            row_length_m: 110.0,
            row_spacing_m: 5.0,
            tree_spacing_m: 1.2,
            headland_m: 8.0,
            side_margin_m: 6.0,
            post_offset_m: 1.0,
            heading_deg: 0.0,
            origin_m: [0.0, 0.0],
            row_start_offsets_m: Vec::new(),
            row_end_offsets_m: Vec::new(),
            row_bow_m: 0.0,
        }
    }
}

impl Default for TerrainConfig {
    fn default() -> Self {
        TerrainConfig {
            slope_along_deg: 0.0,
            slope_across_deg: 0.0,
            hills: Vec::new(),
            roughness_m: 0.02,
            roughness_wavelength_m: 3.0,
        }
    }
}

impl Default for LandmarkConfig {
    fn default() -> Self {
        LandmarkConfig {
            tape_height_m: 0.5,
            tape_band_m: 0.3,
            post_radius_m: 0.05,
            post_height_m: 2.2,
            corner_landmarks: false,
            corner_offset_m: 4.5,
            extra_reflectors: Vec::new(),
            missing: Vec::new(),
        }
    }
}

impl Default for TreeConfig {
    fn default() -> Self {
        TreeConfig {
            trunk_radius_m: [0.04, 0.08],
            canopy_height_m: [2.8, 3.6],
            canopy_radius_m: [0.6, 0.9],
            lowest_branch_m: [0.4, 0.8],
            canopy_density_per_m: 2.5,
            missing_fraction: 0.03,
            position_jitter_m: 0.05,
        }
    }
}

impl VehicleConfig {
    /// Distance between the left and right wheel contacts (m): the overall width less the
    /// tyres' outer half-widths (0.1 m a side), at least 0.5 m.
    pub fn track_m(&self) -> f64 {
        (self.width_m - 0.2).max(0.5)
    }
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            wheelbase_m: 1.9,
            max_steer_deg: 30.0,
            max_steer_rate_deg_s: 45.0,
            max_speed_mps: 2.5,
            max_accel_mps2: 0.8,
            wheel_radius_m: 0.3,
            width_m: 1.5,
            length_m: 3.0,
            front_overhang_m: 2.5,
            lidar_mount: MountConfig {
                xyz_m: [2.3, 0.0, 0.5],
                rpy_deg: [0.0, 0.0, 0.0],
            },
            camera_mount: MountConfig {
                xyz_m: [2.4, 0.0, 1.2],
                rpy_deg: [0.0, 10.0, 0.0],
            },
        }
    }
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig {
            profile: "nominal".into(),
            wheel_radius_scale_error: None,
            steer_offset_deg: None,
            wheel_ticks_per_rev: None,
            steer_resolution_deg: None,
            steer_noise_deg: None,
            slip_long_base: None,
            slip_long_per_grade: None,
            slip_lat_per_grade: None,
            slip_yaw_per_lat_accel: None,
            slip_noise: None,
            lidar_range_std_m: None,
            lidar_dropout: None,
            lidar_spurious: None,
            motor_speed_ripple: None,
            driver_lateral_std_m: None,
        }
    }
}

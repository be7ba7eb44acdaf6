//! `orchard eval` subcommands: trajectory metrics that match evo's `evo_ape` / `evo_rpe`.

use std::path::PathBuf;

use anyhow::{bail, Context};
use orchard_eval::align::Applied;
use orchard_eval::{
    pipeline, AlignOptions, CommonOptions, DeltaUnit, Evaluation, Format, PairOptions,
    PoseRelation, RpeOptions,
};

/// `orchard eval` subcommands.
#[derive(clap::Subcommand)]
pub enum Command {
    /// Absolute pose error of an estimate against a reference (evo_ape semantics).
    Ape(ApeArgs),
    /// Relative pose error of an estimate against a reference (evo_rpe semantics).
    Rpe(RpeArgs),
    /// Landmark-map error of a block map against the truth in a simulated bag.
    Map(crate::cmd::eval_map::Args),
}

/// Input file format.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum FormatArg {
    /// `t tx ty tz qx qy qz qw`, single-space separated.
    Tum,
    /// 12 entries of a 3x4 pose matrix per line, no timestamps.
    Kitti,
    /// EuRoC ground-truth CSV as reference, TUM estimate.
    Euroc,
    /// ROS 2 bag (MCAP) given with --bag; REFERENCE and ESTIMATE are topics (PoseStamped,
    /// TransformStamped or Odometry).
    Bag,
}

/// Options shared by `ape` and `rpe`.
#[derive(clap::Args)]
pub struct CommonArgs {
    /// Reference trajectory file (with --format bag: the reference topic).
    pub reference: PathBuf,
    /// Estimated trajectory file (with --format bag: the estimate topic).
    pub estimate: PathBuf,
    /// Format of both files.
    #[arg(long, value_enum, default_value = "tum")]
    pub format: FormatArg,
    /// The bag holding both topics, for --format bag.
    #[arg(long, value_name = "BAG")]
    pub bag: Option<PathBuf>,
    /// Pose relation the error is based on: full, trans_part, rot_part, angle_deg, angle_rad,
    /// point_distance (rpe also point_distance_error_ratio).
    #[arg(short = 'r', long, alias = "pose_relation", default_value = "trans_part", value_parser = parse_relation)]
    pub pose_relation: PoseRelation,
    /// Align the estimate onto the reference with Umeyama's method (SE(3), or Sim(3) with -s).
    #[arg(short = 'a', long)]
    pub align: bool,
    /// Correct the scale with Umeyama's method.
    #[arg(short = 's', long, alias = "correct_scale")]
    pub correct_scale: bool,
    /// Align the estimate's first pose onto the reference's first pose.
    #[arg(long, alias = "align_origin", conflicts_with = "align")]
    pub align_origin: bool,
    /// Number of poses (from the start) used for the Umeyama fit; default all.
    #[arg(long, alias = "n_to_align", allow_negative_numbers = true)]
    pub n_to_align: Option<i64>,
    /// Maximum timestamp difference for association, seconds.
    #[arg(long, alias = "t_max_diff", default_value_t = 0.01)]
    pub t_max_diff: f64,
    /// Time offset added to the estimate's timestamps, seconds.
    #[arg(
        long,
        alias = "t_offset",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub t_offset: f64,
    /// Print exactly one JSON object with the statistics and the pair count.
    #[arg(long)]
    pub json: bool,
    /// Write PNG plots (trajectory coloured by error, error over time) into this directory.
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
}

/// `orchard eval ape` arguments.
#[derive(clap::Args)]
pub struct ApeArgs {
    #[command(flatten)]
    common: CommonArgs,
}

/// `orchard eval rpe` arguments.
#[derive(clap::Args)]
pub struct RpeArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Delta between the poses of a pair.
    #[arg(short = 'd', long, default_value_t = 1.0)]
    delta: f64,
    /// Unit of the delta: f (frames), m (metres), d (degrees), r (radians).
    #[arg(short = 'u', long, alias = "delta_unit", default_value = "f", value_parser = parse_unit)]
    delta_unit: DeltaUnit,
    /// Relative delta tolerance for --all-pairs.
    #[arg(short = 't', long, alias = "delta_tol", default_value_t = 0.1)]
    delta_tol: f64,
    /// Use all pairs instead of consecutive pairs.
    #[arg(long, alias = "all_pairs")]
    all_pairs: bool,
    /// Select the pairs on the reference instead of the estimate.
    #[arg(long, alias = "pairs_from_reference")]
    pairs_from_reference: bool,
}

fn parse_relation(s: &str) -> Result<PoseRelation, String> {
    s.parse()
        .map_err(|e: orchard_eval::EvalError| e.to_string())
}

fn parse_unit(s: &str) -> Result<DeltaUnit, String> {
    s.parse()
        .map_err(|e: orchard_eval::EvalError| e.to_string())
}

/// Loads reference and estimate as the format says.
fn load(c: &CommonArgs) -> anyhow::Result<(orchard_eval::Trajectory, orchard_eval::Trajectory)> {
    let format = match c.format {
        FormatArg::Tum => Format::Tum,
        FormatArg::Kitti => Format::Kitti,
        FormatArg::Euroc => Format::Euroc,
        FormatArg::Bag => {
            let Some(bag) = &c.bag else {
                bail!("--format bag needs --bag FILE; REFERENCE and ESTIMATE are then topic names");
            };
            let (r, e) = (c.reference.to_string_lossy(), c.estimate.to_string_lossy());
            return Ok(orchard_eval::formats::read_bag_topics(bag, &r, &e)?);
        }
    };
    if c.bag.is_some() {
        bail!("--bag is only used with --format bag");
    }
    Ok(pipeline::load_pair(format, &c.reference, &c.estimate)?)
}

fn common_options(a: &CommonArgs) -> CommonOptions {
    CommonOptions {
        relation: a.pose_relation,
        align: AlignOptions {
            align: a.align,
            correct_scale: a.correct_scale,
            n_to_align: a.n_to_align,
            align_origin: a.align_origin,
        },
        t_max_diff: a.t_max_diff,
        t_offset: a.t_offset,
    }
}

/// Runs an `orchard eval` subcommand.
pub fn run(c: Command) -> anyhow::Result<()> {
    match c {
        Command::Map(a) => crate::cmd::eval_map::run(a),
        Command::Ape(a) => {
            let c = &a.common;
            if c.pose_relation == PoseRelation::PointDistanceErrorRatio {
                bail!("pose relation point_distance_error_ratio is only available for rpe");
            }
            let (r, e) = load(c)?;
            let ev = pipeline::ape(r, e, &common_options(c)).with_context(|| against(c))?;
            let title = format!("APE w.r.t. {}", describe(c.pose_relation));
            report(c, &ev, &title, "ape")
        }
        Command::Rpe(a) => {
            let c = &a.common;
            let (r, e) = load(c)?;
            let ro = RpeOptions {
                pairing: PairOptions {
                    delta: a.delta,
                    unit: a.delta_unit,
                    rel_tol: a.delta_tol,
                    all_pairs: a.all_pairs,
                },
                pairs_from_reference: a.pairs_from_reference,
            };
            let ev = pipeline::rpe(r, e, &common_options(c), &ro).with_context(|| against(c))?;
            let title = format!(
                "RPE w.r.t. {}\nfor delta = {} ({}) using {} pairs",
                describe(c.pose_relation),
                a.delta,
                a.delta_unit,
                if a.all_pairs { "all" } else { "consecutive" }
            );
            report(c, &ev, &title, "rpe")
        }
    }
}

fn against(c: &CommonArgs) -> String {
    format!(
        "evaluating {} against {}",
        c.estimate.display(),
        c.reference.display()
    )
}

fn describe(r: PoseRelation) -> String {
    let name = match r {
        PoseRelation::Full => "full transformation",
        PoseRelation::TransPart => "translation part",
        PoseRelation::RotPart => "rotation part",
        PoseRelation::AngleDeg => "rotation angle in degrees",
        PoseRelation::AngleRad => "rotation angle in radians",
        PoseRelation::PointDistance => "point distance",
        PoseRelation::PointDistanceErrorRatio => "point distance error ratio",
    };
    let unit = r.unit();
    if unit.is_empty() {
        format!("{name} (unit-less)")
    } else {
        format!("{name} ({unit})")
    }
}

fn report(c: &CommonArgs, ev: &Evaluation, title: &str, kind: &str) -> anyhow::Result<()> {
    if let Some(dir) = &c.plot {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating plot directory {}", dir.display()))?;
        let files = orchard_eval::plot::write_plots(dir, kind, ev, c.pose_relation)?;
        for f in files {
            eprintln!("wrote {}", f.display());
        }
    }
    if c.json {
        println!("{}", serde_json::to_string(&ev.stats)?);
        return Ok(());
    }
    let align = match ev.applied {
        Applied::Umeyama(s) if c.align && c.correct_scale => {
            format!("(with Sim(3) Umeyama alignment, scale {})", s.c)
        }
        Applied::Umeyama(_) if c.align => "(with SE(3) Umeyama alignment)".to_string(),
        Applied::Umeyama(s) => format!("(scale corrected, scale {})", s.c),
        Applied::Origin(_) => "(with origin alignment)".to_string(),
        Applied::None => "(not aligned)".to_string(),
    };
    let s = &ev.stats;
    println!("{title}\n{align}\n");
    for (k, v) in [
        ("max", s.max),
        ("mean", s.mean),
        ("median", s.median),
        ("min", s.min),
        ("rmse", s.rmse),
        ("sse", s.sse),
        ("std", s.std),
    ] {
        println!("{k:>10}\t{v:.6}");
    }
    println!("{:>10}\t{}", "pairs", s.pairs);
    Ok(())
}

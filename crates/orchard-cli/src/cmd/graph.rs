//! `orchard graph` subcommands: pose-graph optimisation of g2o files.
//!
//! Error convention: `chi2 = Σ eᵀΩe` (robustified as `Σ ρ(eᵀΩe)` when a kernel is set);
//! GTSAM's `graph.error` is `0.5·chi2`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use orchard_graph::g2o::{self, InitMode};
use orchard_graph::{marginal_covariances, optimize, FactorKind, Method, Params, RobustKernel};

/// `orchard graph` subcommands.
#[derive(clap::Subcommand)]
pub enum Command {
    /// Optimise a g2o pose graph (Levenberg-Marquardt or Gauss-Newton on a sparse system).
    Optimize(OptimizeArgs),
}

/// Optimiser choice.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum SolverArg {
    /// Levenberg-Marquardt (GTSAM's default schedule).
    Lm,
    /// Gauss-Newton.
    Gn,
}

/// Initial-guess choice.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum InitArg {
    /// Chain of odometry edges i -> i+1 composed from the first pose.
    Odometry,
    /// Vertex values in the file (the default when the file has VERTEX lines).
    File,
    /// Chordal relaxation: rotations, then translations, by linear least squares.
    Chordal,
}

/// Policy for non-positive-definite information matrices.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum NonPdArg {
    /// Reject the file, naming the line.
    Error,
    /// Reproduce GTSAM's implicit partial-Cholesky handling.
    Gtsam,
}

/// Arguments of `orchard graph optimize`.
#[derive(clap::Args)]
pub struct OptimizeArgs {
    /// Input g2o file.
    pub input: PathBuf,
    /// Output g2o file with the optimised estimate (written atomically).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Optimiser.
    #[arg(long, value_enum, default_value = "lm")]
    pub solver: SolverArg,
    /// Maximum number of iterations.
    #[arg(long, default_value_t = 100)]
    pub max_iters: usize,
    /// Initial guess; default `file` when the file has VERTEX lines, else `odometry`.
    #[arg(long, value_enum)]
    pub init: Option<InitArg>,
    /// Relative error-decrease tolerance (on GTSAM's error = chi2/2).
    #[arg(long, default_value_t = 1e-5)]
    pub rel_tol: f64,
    /// Absolute error-decrease tolerance (on GTSAM's error = chi2/2).
    #[arg(long, default_value_t = 1e-5)]
    pub abs_tol: f64,
    /// Robust kernel for loop closures (edges between non-consecutive ids), e.g. `huber:1.345`
    /// or `cauchy:1`.
    #[arg(long, value_parser = parse_kernel)]
    pub robust: Option<RobustKernel>,
    /// Non-positive-definite information matrices: `error` (default) or `gtsam` (use the
    /// partial-Cholesky square root GTSAM's readG2o ends up with, with a warning).
    #[arg(long, value_enum, default_value = "error")]
    pub non_pd_info: NonPdArg,
    /// Vertex ids whose marginal covariance (tangent space, GTSAM order) is reported after the
    /// optimisation, comma separated.
    #[arg(long, value_delimiter = ',')]
    pub marginals: Vec<u64>,
    /// Print exactly one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

fn parse_kernel(s: &str) -> Result<RobustKernel, String> {
    RobustKernel::parse(s)
        .ok_or_else(|| format!("expected huber:K or cauchy:K with K > 0, got '{s}'"))
}

/// Runs an `orchard graph` subcommand.
pub fn run(c: Command) -> anyhow::Result<()> {
    match c {
        Command::Optimize(a) => run_optimize(a),
    }
}

fn run_optimize(a: OptimizeArgs) -> anyhow::Result<()> {
    let mode = match a.init {
        Some(InitArg::Odometry) => InitMode::Odometry,
        Some(InitArg::File | InitArg::Chordal) | None => InitMode::File,
    };
    let t_parse = Instant::now();
    let opts = g2o::ReadOptions {
        init: mode,
        non_pd: match a.non_pd_info {
            NonPdArg::Error => g2o::NonPdPolicy::Error,
            NonPdArg::Gtsam => g2o::NonPdPolicy::Gtsam,
        },
    };
    let mut file = g2o::read_g2o_with(&a.input, opts)
        .with_context(|| format!("reading {}", a.input.display()))?;
    let parse_seconds = t_parse.elapsed().as_secs_f64();
    let chordal = matches!(a.init, Some(InitArg::Chordal));
    let init_used = if chordal {
        "chordal"
    } else if file.vertex_lines == 0 || mode == InitMode::Odometry {
        "odometry"
    } else {
        "file"
    };
    for w in &file.warnings {
        eprintln!("warning: {w}");
    }
    if let Some(k) = a.robust {
        let g = &file.graph;
        let loops: Vec<bool> = g
            .factors()
            .iter()
            .map(|f| match f.kind.vars() {
                (i, Some(j)) => {
                    let pose_pair = !matches!(
                        f.kind,
                        FactorKind::PointSe2 { .. }
                            | FactorKind::PointSe3 { .. }
                            | FactorKind::RangeBearing2 { .. }
                    );
                    pose_pair && g.id(i).abs_diff(g.id(j)) != 1
                }
                _ => false,
            })
            .collect();
        let mut it = loops.into_iter();
        file.graph
            .set_kernel(Some(k), |_| it.next().unwrap_or(false));
    }
    let anchored = file.graph.anchor_if_needed();
    let t_init = Instant::now();
    if chordal {
        orchard_graph::chordal_initialise(&mut file.graph).context("chordal initialisation")?;
    }
    let init_seconds = t_init.elapsed().as_secs_f64();
    let params = Params {
        method: match a.solver {
            SolverArg::Lm => Method::LevenbergMarquardt,
            SolverArg::Gn => Method::GaussNewton,
        },
        max_iterations: a.max_iters,
        relative_tol: a.rel_tol,
        absolute_tol: a.abs_tol,
        ..Params::default()
    };
    let report = optimize(&mut file.graph, &params)?;
    if let Some(out) = &a.out {
        g2o::write_g2o(&file.graph, out).with_context(|| format!("writing {}", out.display()))?;
    }
    let marginals = if a.marginals.is_empty() {
        Vec::new()
    } else {
        let covs =
            marginal_covariances(&file.graph, &a.marginals).context("marginal covariances")?;
        a.marginals
            .iter()
            .zip(covs)
            .map(|(id, c)| {
                let rows: Vec<Vec<f64>> = (0..c.nrows())
                    .map(|r| (0..c.ncols()).map(|k| c[(r, k)]).collect())
                    .collect();
                (*id, rows)
            })
            .collect()
    };
    let poses = file.graph.num_poses();
    let landmarks = file.graph.len() - poses;
    if a.json {
        let obj = serde_json::json!({
            "input": a.input.display().to_string(),
            "poses": poses,
            "landmarks": landmarks,
            "edges": file.edges,
            "solver": match a.solver { SolverArg::Lm => "lm", SolverArg::Gn => "gn" },
            "init": init_used,
            "anchored_vertex": anchored,
            "initial_chi2": report.initial_chi2,
            "final_chi2": report.final_chi2,
            "initial_error": 0.5 * report.initial_chi2,
            "final_error": 0.5 * report.final_chi2,
            "error_convention": "chi2 = sum e^T Omega e; error = 0.5 chi2 (GTSAM graph.error)",
            "iterations": report.iterations,
            "linear_solves": report.linear_solves,
            "seconds": report.seconds,
            "parse_seconds": parse_seconds,
            "init_seconds": init_seconds,
            "converged": report.converged(),
            "stop_reason": report.stop_reason.as_str(),
            "lambda": report.lambda,
            "factor_nnz": report.factor_nnz,
            "warnings": file.warnings,
            "marginals": marginals.iter().map(|(id, m)| serde_json::json!({"id": id, "covariance": m})).collect::<Vec<_>>(),
            "out": a.out.as_ref().map(|p| p.display().to_string()),
        });
        println!("{obj}");
    } else {
        println!("poses          {poses}");
        if landmarks > 0 {
            println!("landmarks      {landmarks}");
        }
        println!("edges          {}", file.edges);
        println!("initial guess  {init_used}");
        if let Some(id) = anchored {
            println!("anchored       vertex {id} (held fixed)");
        }
        println!(
            "initial chi2   {:.10e}  (GTSAM error {:.10e})",
            report.initial_chi2,
            0.5 * report.initial_chi2
        );
        println!(
            "final chi2     {:.10e}  (GTSAM error {:.10e})",
            report.final_chi2,
            0.5 * report.final_chi2
        );
        println!("iterations     {}", report.iterations);
        println!(
            "stop reason    {}{}",
            report.stop_reason.as_str(),
            if report.converged() {
                " (converged)"
            } else {
                " (not converged)"
            }
        );
        println!(
            "time           {:.4} s (solve), {:.4} s (parse)",
            report.seconds, parse_seconds
        );
        for (id, m) in &marginals {
            println!("marginal {id}:");
            for row in m {
                let cells: Vec<String> = row.iter().map(|v| format!("{v:12.4e}")).collect();
                println!("  {}", cells.join(" "));
            }
        }
        if let Some(out) = &a.out {
            println!("wrote          {}", out.display());
        }
    }
    Ok(())
}

//! The `orchard` binary: argument parsing, progress bars and wiring; no algorithms live here.

mod cmd;

use clap::{Parser, Subcommand};

/// Orchard navigation stack: simulate blocks, record ROS 2 bags, map, localize and evaluate.
#[derive(Parser)]
#[command(name = "orchard", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Main job: simulate flat and steep blocks, evaluate odometry and mapping, write a report.
    Demo(cmd::demo::Args),
    /// Simulate a block drive and record it as a ROS 2 bag (MCAP).
    Sim(cmd::sim::Args),
    /// Summarise a bag like `ros2 bag info`.
    Info(cmd::info::Args),
    /// Describe or check a world (built-in name or TOML file).
    World(cmd::world::Args),
    /// Pose-graph tools.
    #[command(subcommand)]
    Graph(cmd::graph::Command),
    /// Evaluation tools.
    #[command(subcommand)]
    Eval(cmd::eval::Command),
    /// Build a block map of landmarks and rows from a mapping drive's bag.
    Map(cmd::map::Args),
    /// Drive a simulated block in closed loop with the autonomy stack over a block map.
    Run(cmd::run::Args),
    /// Plan a coverage route over a block map: lane order and headland turns.
    Plan(cmd::plan::Args),
    /// Export data from bags.
    #[command(subcommand)]
    Export(cmd::export::Command),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => cmd::demo::run(a),
        Command::Sim(a) => cmd::sim::run(a),
        Command::Info(a) => cmd::info::run(a),
        Command::World(a) => cmd::world::run(a),
        Command::Graph(c) => cmd::graph::run(c),
        Command::Eval(c) => cmd::eval::run(c),
        Command::Export(c) => cmd::export::run(c),
        Command::Map(a) => cmd::map::run(a),
        Command::Plan(a) => cmd::plan::run(a),
        Command::Run(a) => cmd::run::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

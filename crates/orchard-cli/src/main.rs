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
    /// Height-filtered occupancy grids and A* paths (the second paper's navigation maps).
    #[command(subcommand)]
    Grid(cmd::grid::Command),
    /// Export data from bags.
    #[command(subcommand)]
    Export(cmd::export::Command),
    /// RGB-D visual odometry over a bag's camera streams (the second paper's ORB odometry).
    Vo(cmd::vo::Args),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => cmd::demo::run(a),
        Command::Sim(a) => cmd::sim::run(a),
        Command::Info(a) => cmd::info::run(a),
        Command::World(a) => cmd::world::run(a),
        Command::Graph(c) => cmd::graph::run(c),
        Command::Grid(c) => cmd::grid::run(c),
        Command::Eval(c) => cmd::eval::run(c),
        Command::Export(c) => cmd::export::run(c),
        Command::Map(a) => cmd::map::run(a),
        Command::Vo(a) => cmd::vo::run(a),
        Command::Plan(a) => cmd::plan::run(a),
        Command::Run(a) => cmd::run::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {}", error_chain(&e));
        std::process::exit(1);
    }
}

/// The error and its causes, joined by ": ", leaving out a cause whose text the message
/// already holds (the library errors name their cause in their own message).
fn error_chain(e: &anyhow::Error) -> String {
    let mut msg = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !msg.contains(&c) {
            msg.push_str(": ");
            msg.push_str(&c);
        }
    }
    msg
}

#[cfg(test)]
mod tests {
    use super::error_chain;

    #[test]
    fn causes_already_in_the_message_are_not_repeated() {
        #[derive(Debug, thiserror::Error)]
        #[error("map.json: read: {source}")]
        struct Read {
            source: std::io::Error,
        }
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e = anyhow::Error::new(Read { source: io }).context("loading the map");
        assert_eq!(
            error_chain(&e),
            "loading the map: map.json: read: no such file"
        );
        let plain = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_chain(&plain), "outer: inner");
    }
}

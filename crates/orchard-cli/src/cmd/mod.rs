//! One module per subcommand.

pub mod demo;
pub mod eval;
pub mod eval_map;
pub mod export;
pub mod graph;
pub mod info;
pub mod map;
pub mod map_plots;
pub mod plan;
pub mod run;
pub mod sim;
pub mod world;

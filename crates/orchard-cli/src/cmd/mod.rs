//! One module per subcommand.

pub mod eval;
pub mod export;
pub mod graph;
pub mod info;
pub mod sim;
pub mod world;

//! g2o text-format I/O: reader (with initialisation of missing vertices) and atomic writer.

pub mod init;
pub mod read;
pub mod write;

pub use init::{InitMode, VertexKind};
pub use read::{
    parse_g2o, parse_g2o_with, read_g2o, read_g2o_with, G2oFile, NonPdPolicy, ReadOptions,
};
pub use write::{to_g2o_string, write_g2o};

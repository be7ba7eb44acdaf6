//! PNG plots (in progress).

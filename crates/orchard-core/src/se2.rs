//! SE(2) Lie-group operations (placeholder; filled by the graph work).

//! SE(3) Lie-group operations (placeholder; filled by the graph work).

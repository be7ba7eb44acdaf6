//! Built-in worlds, selectable by name: `flat`, `steep`, `narrow`, `plot` (see `worlds/*.toml`).

/// `(name, TOML text)` of every built-in world.
pub const BUILTINS: [(&str, &str); 4] = [
    ("flat", include_str!("../worlds/flat.toml")),
    ("steep", include_str!("../worlds/steep.toml")),
    ("narrow", include_str!("../worlds/narrow.toml")),
    ("plot", include_str!("../worlds/plot.toml")),
];

/// TOML text of a built-in world.
pub fn builtin_toml(name: &str) -> Option<&'static str> {
    BUILTINS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// Names of the built-in worlds.
pub fn builtin_names() -> Vec<&'static str> {
    BUILTINS.iter().map(|(n, _)| *n).collect()
}

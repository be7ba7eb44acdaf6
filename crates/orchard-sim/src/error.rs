//! Errors of a simulation run.

/// Why a simulation could not run or finish.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The route cannot be driven in this world.
    #[error(transparent)]
    Route(#[from] crate::route::RouteError),
    /// Writing the bag failed.
    #[error(transparent)]
    Bag(#[from] orchard_io::IoError),
    /// The world or truth could not be serialised into the bag.
    #[error("cannot serialise the world into the bag: {0}")]
    Serialize(String),
    /// The driver did not reach the end of the route in time.
    #[error("the driver did not finish the route within {seconds:.0} s of simulated time ({progress_m:.1} of {route_m:.1} m driven)")]
    DidNotFinish {
        /// Time budget (s).
        seconds: f64,
        /// Distance along the route reached (m).
        progress_m: f64,
        /// Route length (m).
        route_m: f64,
    },
    /// An option of the run is out of range.
    #[error("invalid option `{name}`: expected {expected}, got {got}")]
    InvalidOption {
        /// The option.
        name: &'static str,
        /// What would be accepted.
        expected: &'static str,
        /// What was given.
        got: String,
    },
}

//! The points of a scenario's sweep (docs/model.md §7.1): the sizes that
//! key every random stream, the horizon, and the belief mode and arrival
//! rate that do not.

use agent::belief::BeliefMode;
use std::fmt;

/// The parameters that identify one point of a scenario's sweep: part of
/// every random stream's key (`world::seed`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Point {
    pub patients: u32,
    pub resources: u32,
    pub conditions: u32,
    pub pathway_length: u32,
}

/// The horizon `tau`: fixed, or proportional to the number of patients.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Horizon {
    Steps(u32),
    PerPatient(u32),
}

impl Horizon {
    pub fn steps(self, n_patients: u32) -> u32 {
        match self {
            Horizon::Steps(s) => s,
            Horizon::PerPatient(k) => k.saturating_mul(n_patients),
        }
    }
}

impl fmt::Display for Horizon {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Horizon::Steps(s) => write!(f, "{s}"),
            Horizon::PerPatient(k) => write!(f, "{k}N"),
        }
    }
}

/// One point of a scenario's sweep, with its horizon.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweepPoint {
    /// The sizes: every random stream's coordinates (`scenario::world::seed`). The
    /// belief mode and the arrival rate are not among them, so every mode
    /// and every rate of a point sees the same draws and the same health
    /// randomness (and, at each rate, the same arrival stream's uniforms:
    /// a rate scales the gaps between arrivals).
    pub point: Point,
    pub horizon: u32,
    pub beliefs: BeliefMode,
    /// The Poisson arrival rate (`[arrivals] rate`); `None` when the
    /// scenario has no Poisson arrivals (or the point was made without a
    /// scenario: the ward's first rate, [`Ward::rate_of`](super::Ward::rate_of)).
    pub rate: Option<f64>,
    /// The tâtonnement's settings (`[priced]`), read with `beliefs =
    /// "priced"` only.
    pub priced: protocol::prices::PriceSettings,
}

impl SweepPoint {
    /// A point from explicit sizes, for populations built without a scenario
    /// file (tests, benchmarks, tools).
    pub fn new(
        patients: u32,
        resources: u32,
        conditions: u32,
        pathway_length: u32,
        horizon: u32,
    ) -> SweepPoint {
        SweepPoint {
            point: Point {
                patients,
                resources,
                conditions,
                pathway_length,
            },
            horizon,
            beliefs: BeliefMode::Paper,
            rate: None,
            priced: protocol::prices::PriceSettings::default(),
        }
    }

    /// The same point with another belief mode.
    pub fn with_beliefs(self, beliefs: BeliefMode) -> SweepPoint {
        SweepPoint { beliefs, ..self }
    }

    /// The same point with another Poisson arrival rate.
    pub fn with_rate(self, rate: Option<f64>) -> SweepPoint {
        SweepPoint { rate, ..self }
    }
}

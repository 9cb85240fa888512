//! Scenarios and experiments: scenario files, population draws from the
//! paper's priors, the ground-truth simulator and the experiment runner, and
//! the documents the `scenario` command prints.
//!
//! # Layout
//!
//! - [`config`]: scenario files (TOML) parsed into a validated [`Scenario`].
//! - [`method`]: the methods a scenario compares.
//! - [`population`]: one draw's condition profiles, patient models and
//!   solved MDPs, each from its own seeded stream.
//! - [`simulate`]: one trial with common random numbers.
//! - [`experiment`]: the sweep x draws x trials x methods runner.
//! - [`bids`]: explicit bid matrices for `scenario allocate`.
//! - [`report`]: JSON, CSV and table output.

pub mod bids;
pub mod config;
pub mod experiment;
pub mod method;
pub mod population;
pub mod report;
pub mod simulate;

pub use config::{Scenario, SweepPoint};
pub use method::Method;
pub use population::Population;
pub use simulate::{Simulator, TrialOutcome};

//! Scenarios and experiments: the experimenter's side. Scenario files,
//! population draws from the paper's priors, the ground-truth simulator and
//! the experiment runner, the centralised planners, the documents the
//! `scenario` command prints, and the run as real processes.
//!
//! # Layout
//!
//! Each room imports only the rooms listed after it, never one before
//! (`tests/tests/layout.rs` checks that no two modules import each other,
//! directly or through others):
//!
//! - [`live`]: deployments, trust, launched processes, the collector,
//!   replay and soak.
//! - [`commands`]: the document-building commands (`simulate`,
//!   `inspect`, `allocate`, `optimum`, `bound`): each one's checks and its
//!   document, for the `scenario` binary and the Python binding alike.
//! - [`output`]: the documents, figures and the ward timeline.
//! - [`sim`]: the simulator, calibration, the experiment runner, paired
//!   statistics and the memory budget.
//! - [`planners`]: the full multiagent MDP, UCT, the exact optimum and the
//!   Lagrangian bound.
//! - [`world`]: population draws and their seeded streams, resolved
//!   trials, resource classes and the rules of one step.
//! - [`config`]: scenario files (TOML) parsed into a validated
//!   [`Scenario`], the methods they compare and bid matrices.

pub mod commands;
pub mod config;
pub mod live;
pub mod output;
pub mod planners;
pub mod sim;
pub mod world;

pub use config::method::Method;
pub use config::{Scenario, SweepPoint};
pub use sim::simulate::{Simulator, TrialOutcome};
pub use world::population::Population;

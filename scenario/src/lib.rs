//! Scenarios and experiments: scenario files, population draws from the
//! paper's priors, the ground-truth simulator and the experiment runner, and
//! the documents the `scenario` command prints.
//!
//! # Layout
//!
//! - [`budget`]: what a run will need in memory, estimated from its
//!   scenario before anything runs, and refused when it cannot fit.
//! - [`config`]: scenario files (TOML) parsed into a validated [`Scenario`].
//! - [`method`]: the methods a scenario compares.
//! - [`population`]: one draw's condition profiles, patient models and
//!   solved MDPs, each from its own seeded stream.
//! - [`simulate`]: one trial with common random numbers (and, with
//!   `beliefs = "learned"`, the market statistics each patient learns from).
//! - [`calibrate`]: `beliefs = "calibrated"`: the offline fixed point of
//!   the obtention beliefs.
//! - [`mmdp`]: the full multiagent MDP as a generative model: feasible joint
//!   actions, enumerated lazily, and the joint step.
//! - [`uct`]: UCT over the full multiagent MDP.
//! - [`optimum`]: exact dynamic programming over the joint state: the
//!   optimal policy's value and every mechanism's exact value.
//! - [`experiment`]: the sweep x draws x trials x methods runner.
//! - [`paired`]: each method's paired difference from a reference method,
//!   with a two-stage bootstrap interval over draws and trials.
//! - [`bids`]: explicit bid matrices for `scenario allocate`.
//! - [`report`]: JSON, CSV and table output.
//! - [`plot`]: paper-style figures (SVG or PNG) of a run's results and of the
//!   compute time per allocation step.
//! - [`timeline`]: the ward timeline, one trial drawn as a row per
//!   patient (health at each step, resource uses, arrival and discharge),
//!   from plain data that [`timeline::Timeline::of_trial`] builds from a
//!   recorded trial.
//! - [`trial`]: one trial of a scenario (sizes, draw, trial), resolved and
//!   checked: what `simulate`, `inspect`, `deploy` and `launch` share.
//! - [`deploy`]: `scenario deploy`: a trial's ward file and one patient card
//!   per patient, and the compose override that runs them.
//! - [`trust`]: the run's users and passwords, each process's zenoh
//!   configuration, the router's access control, the TLS authority.
//! - [`collect`]: the statistics collector that gathers the agents' reports.
//! - [`gather`]: `scenario collect`, that collector as a process of its
//!   own, until the auctioneer's log finishes and the reports are whole.
//! - [`launch`]: `scenario launch`, one trial as real processes started
//!   from a deployment.
//! - [`router`]: `scenario router`, a plain zenoh router.
//! - [`replay`]: `scenario replay`, a run recomputed from the auctioneer's
//!   log and the deployment's cards: every step's grants checked against
//!   the mechanism, and the outcome `simulate` prints.
//! - [`soak`]: `scenario soak`, runs back to back through a router under a
//!   seeded nemesis that kills and restarts processes, each run checked
//!   against its replay, every process's memory watched.

pub mod bids;
pub mod bound;
pub mod budget;
pub mod calibrate;
pub mod classes;
pub mod collect;
pub mod config;
pub mod deploy;
pub mod experiment;
pub mod gather;
pub mod launch;
pub mod method;
pub mod mmdp;
pub mod optimum;
pub mod paired;
pub mod plot;
pub mod population;
pub mod prior;
pub mod replay;
pub mod report;
pub mod router;
pub mod seed;
pub mod simulate;
pub mod soak;
pub mod timeline;
pub mod trial;
pub mod trust;
pub mod uct;

pub use config::{Scenario, SweepPoint};
pub use method::Method;
pub use population::Population;
pub use simulate::{Simulator, TrialOutcome};

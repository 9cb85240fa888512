//! A patient agent: its private model, its MDP and its bids, and the
//! process that takes part in a run with them.
//!
//! # Layout
//!
//! The pure parts (no I/O, no clock, no files; randomness only through
//! generators the caller passes in):
//!
//! - [`model`]: the patient's state (`health`, `had`, `have`), its private
//!   health and obtention models, the reward table and the true one-step
//!   dynamics, shared by the planner, the simulator and the full MMDP.
//! - [`solver`]: backward induction, `V`, regret and `Q`, and the bid rule.
//! - [`belief`]: how a patient's belief that a bid wins is formed (the
//!   paper's, calibrated, or learned from the market statistics): the
//!   belief table the solver plans with.
//! - [`learner`]: a learning patient: [`learner::Learner`] follows the
//!   market totals and solves the MDP again when its belief moves.
//! - [`patient`]: one patient moving through a run: what it bids, and how it
//!   advances given its allocation and its health uniform.
//! - [`priced`]: the patient's priced problem (`beliefs = "priced"` and
//!   the Lagrangian bound): its values and its expected use of each
//!   resource at each step under published prices, and the policy it
//!   bids from.
//! - [`card`]: the patient card, the one file a patient's process is
//!   started from, parsed and validated.
//! - [`answer`]: the patient's move in a round ([`answer::answer_round`]).
//! - [`machine`]: the patient's side of a run as a sans-I/O state machine
//!   ([`machine::AgentMachine`]: announcement in, answer out; allocation in,
//!   report out).
//!
//! The process (zenoh, tokio; only with the `net` feature, on by default):
//!
//! - [`service`]: registration, liveliness, and the subscribers that drive
//!   the machine; `src/main.rs` is the `agent` binary.

pub mod answer;
pub mod belief;
pub mod card;
#[cfg(feature = "net")]
pub mod handover;
pub mod learner;
pub mod machine;
pub mod model;
pub mod patient;
pub mod priced;
#[cfg(feature = "net")]
pub mod service;
pub mod solver;

pub use card::PatientCard;
pub use model::{Category, ObtentionCase, PatientModel, ResourceState};
pub use patient::{Patient, Request, StepOutcome};
pub use solver::Policy;

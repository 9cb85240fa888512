//! A patient agent: its private model, its MDP and its bids. Pure: no I/O,
//! no clock; randomness only through generators the caller passes in.
//!
//! # Layout
//!
//! - [`model`]: the patient's state (`health`, `had`, `have`), its private
//!   health and obtention models, the reward table and the true one-step
//!   dynamics, shared by the planner, the simulator and the full MMDP.
//! - [`prior`]: the paper's priors: condition profiles and patient models.
//! - [`seed`]: how every random stream is derived from the scenario seed, so
//!   that any process can rebuild any patient alone.
//! - [`solver`]: backward induction, `V`, regret and `Q`, and the bid rule.
//! - [`patient`]: one patient moving through a run: what it bids, and how it
//!   advances given its allocation and its health uniform.

pub mod model;
pub mod patient;
pub mod prior;
pub mod seed;
pub mod solver;

pub use model::{Category, ObtentionCase, PatientModel, ResourceState};
pub use patient::{Patient, Request, StepOutcome};
pub use solver::Policy;

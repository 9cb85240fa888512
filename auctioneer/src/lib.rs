//! The allocation mechanisms: pure functions from one step's bids (and, for
//! the heuristics, public attributes) to a feasible allocation.
//!
//! # Layout
//!
//! - [`mechanism`]: the [`Mechanism`] names, the bid kind each one asks the
//!   agents for, and [`Allocator`], which runs any of them over a step's bids
//!   after checking them.
//! - [`iterative`]: the iterative auction as a round-by-round state machine,
//!   so that an in-process step and a networked step run the same rounds.
//!
//! Every rule gives each resource to at most one patient and each patient at
//! most one resource, only on resources the patient bid on (for the
//! heuristics: declared eligible), and breaks every tie toward the earlier
//! arrival (the smaller patient id).

pub mod iterative;
pub mod mechanism;

pub use iterative::{best_free_bid, IterativeAuction};
pub use mechanism::{Allocator, Mechanism, MechanismError};

//! The auctioneer: the allocation mechanisms, the rounds of a networked
//! step, and the auctioneer's process.
//!
//! # Layout
//!
//! The pure parts (no I/O, no clock, no files):
//!
//! - [`mechanism`]: the [`Mechanism`] names, the bid kind each one asks the
//!   agents for, and [`Allocator`], which runs any of them over a step's bids
//!   after checking them.
//! - [`iterative`]: the iterative auction as a round-by-round state machine,
//!   so that an in-process step and a networked step run the same rounds.
//! - [`rounds`]: one networked step's rounds as a state machine
//!   ([`rounds::StepMachine`]): answers in, the next announcement or the
//!   allocation out, tested against [`Allocator`].
//! - [`occupancy`]: who is due in a step (arrived, within its own
//!   horizon), who is busy with a use of several steps, and each
//!   resource's free copies, from the ward and the grants alone.
//! - [`registry`]: which agent holds which patient index, and who may
//!   come back.
//! - [`journal`]: the write-ahead log's records, and the parser that reads
//!   a log back for a restarted auctioneer, `scenario launch` and
//!   `scenario replay`.
//!
//! The process (zenoh, tokio, the log file; only with the `net` feature,
//! on by default):
//!
//! - [`service`]: registration, the step loop, the log and the status
//!   queryable, driving the pure parts; `src/main.rs` is the `auctioneer`
//!   binary.
//!
//! Every rule (docs/model.md §5) gives each resource to at most its free
//! copies (one on the paper's ward) and each patient at most one resource,
//! only on resources the patient bid on (for the heuristics: declared
//! eligible), and breaks every tie toward the earlier arrival (the smaller
//! patient id).

pub mod iterative;
pub mod journal;
pub mod mechanism;
pub mod occupancy;
pub mod registry;
pub mod rounds;
#[cfg(feature = "net")]
pub mod service;

pub use iterative::IterativeAuction;
pub use mechanism::{Allocator, Mechanism, MechanismError};

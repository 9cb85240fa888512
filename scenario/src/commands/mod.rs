//! The commands that build a document from a scenario or a bid matrix:
//! each command's checks, in the order the `scenario` command line makes
//! them, and the document it prints. The command line (`cli/`) and the
//! Python binding (`python/`) both call these, so that the same bad input
//! gets the same one-line error (`format!("{e:#}")`, the line after
//! `error: `) and the same input the same document.
//!
//! # Layout
//!
//! - [`flags`]: what several commands take: the size flags, the mechanism
//!   by name, the population they draw, the figure check and the one-line
//!   input error.
//! - [`sweep`]: the loop of `optimum` and `bound` over sizes, draws and
//!   belief modes.
//! - [`simulate`], [`inspect`], [`allocate`], [`optimum`], [`bound`]: one
//!   command each, a request in and its result (and document) out.

pub mod allocate;
pub mod bound;
pub mod flags;
pub mod inspect;
pub mod optimum;
pub mod simulate;
pub mod sweep;

//! The run as real processes: a trial's files ([`deploy`]) and their
//! credentials and access control ([`trust`]), the processes started from
//! them ([`launch`]) and their supervisor ([`procs`]), the statistics
//! collector ([`collect`], [`gather`]), a plain router ([`router`]), the
//! auctioneer's log read as it grows ([`log`]), a run recomputed from that
//! log ([`replay`]) and runs under a nemesis ([`soak`]).
//!
//! All but [`log`] and [`procs`] need the `net` feature (on by default):
//! zenoh sessions, the run's TLS authority, or a deployment's cards.

#[cfg(feature = "net")]
pub mod collect;
#[cfg(feature = "net")]
pub mod deploy;
#[cfg(feature = "net")]
pub mod gather;
#[cfg(feature = "net")]
pub mod launch;
pub mod log;
pub mod procs;
#[cfg(feature = "net")]
pub mod replay;
#[cfg(feature = "net")]
pub mod router;
#[cfg(feature = "net")]
pub mod soak;
#[cfg(feature = "net")]
pub mod trust;

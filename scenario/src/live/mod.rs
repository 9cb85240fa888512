//! The run as real processes: a trial's files ([`deploy`]) and their
//! credentials and access control ([`trust`]), the processes started from
//! them ([`launch`]) and their supervisor ([`procs`]), the statistics
//! collector ([`collect`], [`gather`]), a plain router ([`router`]), the
//! auctioneer's log read as it grows ([`log`]), a run recomputed from that
//! log ([`replay`]) and runs under a nemesis ([`soak`]).

pub mod collect;
pub mod deploy;
pub mod gather;
pub mod launch;
pub mod log;
pub mod procs;
pub mod replay;
pub mod router;
pub mod soak;
pub mod trust;

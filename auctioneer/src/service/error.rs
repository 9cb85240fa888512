//! Why the auctioneer could not run, and [`lock`], which takes a lock
//! even if a thread panicked while holding it.

use protocol::PatientId;
use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};

/// Why the auctioneer could not run.
#[derive(Debug, thiserror::Error)]
pub enum AuctioneerError {
    #[error("join timeout: after {seconds} s, {missing} of {expected} agents had not joined (patients {patients:?}){collector}")]
    JoinTimeout {
        seconds: u64,
        missing: usize,
        expected: u32,
        patients: Vec<PatientId>,
        collector: &'static str,
    },
    #[error("writing the log {path}: {message}")]
    Log { path: PathBuf, message: String },
    #[error("--log: {path}: {message}")]
    LogRefused { path: PathBuf, message: String },
    #[error("step {step}: {message}")]
    Mechanism { step: u32, message: String },
    #[error("{0:#}")]
    Zenoh(anyhow::Error),
}

impl From<anyhow::Error> for AuctioneerError {
    fn from(e: anyhow::Error) -> AuctioneerError {
        AuctioneerError::Zenoh(e)
    }
}

pub(super) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

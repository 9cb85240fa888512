//! What the auctioneer needs to know before it starts.

use crate::Mechanism;
use protocol::ward::Ward;
use std::path::PathBuf;
use std::time::Duration;

/// What the auctioneer needs to know before it starts.
#[derive(Clone, Debug)]
pub struct AuctioneerConfig {
    /// The run's public facts; agents whose card names another ward are
    /// refused.
    pub ward: Ward,
    /// The ward's mechanism, resolved.
    pub mechanism: Mechanism,
    /// How long to wait for every agent to join.
    pub join_timeout: Duration,
    /// How long a round waits for its answers.
    pub round_timeout: Duration,
    /// How long a step waits for its reports.
    pub report_timeout: Duration,
    /// How long to wait, after the run, for the agents to leave.
    pub linger: Duration,
    /// A pause between steps, so that a person (or a test) can watch.
    pub pace: Duration,
    /// Wait for the statistics collector's token before starting.
    pub wait_collector: bool,
    /// The write-ahead log: every allocation is synced to it before it is
    /// published; an existing log of this run is resumed.
    pub log: Option<PathBuf>,
    /// How long a patient (and, on a resume, every patient) may be away
    /// before it is out for good.
    pub grace: Duration,
    /// Whether this process reaches the patients through a router (a
    /// client): while it has none, no deadline runs against them.
    pub through_router: bool,
}

//! `scenario collect`: the statistics collector as a process of its own,
//! for a run deployed by hand or in containers (`scenario launch` runs the
//! same [`Collector`] inside its own process).
//!
//! It joins the run as the deployment's `collector` user, collects every
//! report (and, at the run's end, every agent's handover), and reads the
//! auctioneer's log as it grows. Once the log has its finish record and
//! the collector holds every report the logged steps made (or its patience
//! after the finish ends), it gives the trial's outcome: the rewards from
//! the reports, the grants from the log, the very document `scenario
//! simulate` prints for the trial when nothing was lost.
//!
//! A collector killed and started again mid-run loses nothing the run
//! needs: its book was in memory, but every agent hands all its reports
//! over at the end until the collector that answers holds them all.

use crate::live::collect::Collector;
use crate::live::log::parse_log;
use crate::sim::simulate::TrialOutcome;
use net::{Mode, ZenohArgs};
use protocol::keys::Keys;
use protocol::ward::Ward;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// What `scenario collect` needs.
#[derive(Clone, Debug)]
pub struct GatherConfig {
    /// The run's ward (the deployment's `ward.json`).
    pub ward: Ward,
    /// The auctioneer's write-ahead log, read as it grows.
    pub log: PathBuf,
    /// The collector's session: its credentials and the router.
    pub zenoh: ZenohArgs,
    /// How long the whole run may take.
    pub timeout: Duration,
    /// How long after the log's finish record to wait for missing reports.
    pub patience: Duration,
}

/// What the collector gathered.
#[derive(Clone, Debug)]
pub struct Gathered {
    pub outcome: TrialOutcome,
    /// Why the outcome is not the run's whole (missing reports, a run cut
    /// short, an unreadable log, a timeout); empty when it is.
    pub failures: Vec<String>,
    pub dropped: u64,
}

/// How often the log is read again.
const POLL: Duration = Duration::from_millis(50);

/// Collects one run until its log finishes and its reports are whole.
pub fn gather(config: &GatherConfig) -> anyhow::Result<Gathered> {
    let runtime = net::runtime(2)?;
    let keys = Keys::new(&config.ward.run);
    let n = config.ward.patients as usize;
    let (session, collector) = runtime.block_on(async {
        let session = net::open(&config.zenoh, Mode::Client).await?;
        let collector = Collector::start(&session, &keys, &config.ward).await?;
        anyhow::Ok((session, collector))
    })?;
    tracing::info!(
        "collecting the reports of run {} ({n} patients)",
        config.ward.run
    );
    let started = Instant::now();
    let mut finished_at: Option<Instant> = None;
    let mut failures = Vec::new();
    let (parsed, totals) = loop {
        // A log not there yet: the auctioneer has not started.
        let text = std::fs::read_to_string(&config.log).unwrap_or_default();
        let parsed = parse_log(&text);
        let totals = collector.totals(n, parsed.steps);
        let missing: Vec<(u32, u32)> = totals
            .gaps
            .iter()
            .filter(|(p, _)| !parsed.departed.iter().any(|(d, _)| d == p))
            .copied()
            .collect();
        if parsed.finished {
            let at = *finished_at.get_or_insert_with(Instant::now);
            if missing.is_empty() {
                break (parsed, totals);
            }
            if at.elapsed() > config.patience {
                failures.extend(
                    missing
                        .iter()
                        .map(|(p, t)| format!("no report of patient {p} for step {t}")),
                );
                break (parsed, totals);
            }
        }
        if started.elapsed() > config.timeout {
            failures.push(format!(
                "the run did not finish within {} s ({} steps logged in {})",
                config.timeout.as_secs(),
                parsed.steps,
                config.log.display()
            ));
            break (parsed, totals);
        }
        std::thread::sleep(POLL);
    };
    if let Some(e) = &parsed.error {
        failures.push(format!("the log {}: {e}", config.log.display()));
    }
    if let Some(reason) = &parsed.cut_short {
        failures.push(format!("the run was cut short: {reason}"));
    }
    let dropped = collector.dropped();
    // The agents that were still handing over are done: the book is
    // whole, or the patience is over.
    drop(collector);
    runtime.block_on(async {
        let _ = session.close().await;
    });
    Ok(Gathered {
        outcome: totals.outcome(parsed.allocations),
        failures,
        dropped,
    })
}

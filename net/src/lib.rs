//! The zenoh plumbing the networked processes share (the agent, the
//! auctioneer, `scenario launch`'s collector, `scenario router`, netbench):
//! nothing of the model, the mechanisms or the experiments.
//!
//! With the `net` feature (on by default), module `session`:
//!
//! - `ZenohArgs`: the connection flags every process takes, and
//!   `--zenoh-config FILE` for any other zenoh option, turned into a
//!   `zenoh::Config`; `open` a session with them.
//! - `runtime`: the tokio runtime of every process; `AGENT_ZENOH_RUNTIME`,
//!   the agent's one-thread layout.
//! - `decode_sample`, `encode`, `publisher`, `batched_publisher`,
//!   `put_now`, `put`: messages in and out.
//!
//! Always (the pure crates' users, the Python binding, need no zenoh):
//!
//! - [`FlagError`], [`read_input`]: every binary's flag error and input
//!   reader.
//! - [`init_tracing`]: the log setup of every process.
//! - [`Drops`]: the count of what a process dropped or ignored, with a log
//!   that a flood cannot flood.
//! - [`MemoryLimit`] (module `memory`): the memory a process may plan to
//!   use, the smallest of `MemAvailable`, the rlimits and the cgroup limit;
//!   [`parse_bytes`], [`human`]: sizes in and out.

use std::collections::HashMap;
use std::fmt::Display;
use std::io::IsTerminal;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

mod memory;
#[cfg(feature = "net")]
mod session;

#[cfg(feature = "net")]
pub use session::{
    ask_all, batched_publisher, decode_payload, decode_sample, encode, next_reply, open, publisher,
    put, put_now, runtime, Mode, Replies, ZenohArgs, AGENT_ZENOH_RUNTIME,
};

pub use memory::{
    human, memory_cgroups, parse_bytes, CgroupVersion, MemoryCgroup, MemoryLimit, MEMORY_LIMIT_VAR,
};

/// A flag (or a file or variable it names) that could not be used: one
/// line, most often `--flag: message`, exit status 2. Every binary's flag
/// errors are this one type.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct FlagError(pub String);

impl FlagError {
    /// `flag: message`.
    pub fn of(flag: impl std::fmt::Display, message: impl std::fmt::Display) -> FlagError {
        FlagError(format!("{flag}: {message}"))
    }
}

/// Reads an input file (a card, a ward, a model) as text, naming it in the
/// error: the one place the processes read what they are given, so that
/// the parsers stay pure.
pub fn read_input(file: &std::path::Path) -> Result<String, protocol::input::InputError> {
    std::fs::read_to_string(file)
        .map_err(|e| protocol::input::InputError::file(file, format!("cannot read the file: {e}")))
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Logs to stderr, `warn` and above unless `RUST_LOG` says otherwise: every
/// process of the workspace sets up its log with this.
pub fn init_tracing() {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}

/// What a process dropped (bad payloads) and ignored (well-formed but
/// duplicate, late or unexpected messages). Every drop is logged: the first
/// few of each key family (`bid`, `report`, `announce`, ...) in full, then
/// one in a thousand, so that a flood cannot flood the log.
#[derive(Debug, Default)]
pub struct Drops {
    dropped: AtomicU64,
    ignored: AtomicU64,
    /// Per key family: how many were logged. Bounded by the handful of
    /// key expressions a process subscribes to.
    per_family: Mutex<HashMap<String, u64>>,
}

/// The most key families [`Drops`] keeps a log count for; the rest share
/// one.
pub const MAX_FAMILIES: usize = 32;
const OTHER_FAMILY: &str = "(other keys)";

/// A key without its trailing patient index: `aucmdp/r/bid/3` -> `aucmdp/r/bid`.
fn family(key: &str) -> &str {
    match key.rsplit_once('/') {
        Some((head, last)) if !last.is_empty() && last.bytes().all(|b| b.is_ascii_digit()) => head,
        _ => key,
    }
}

impl Drops {
    fn should_log(&self, key: &str) -> bool {
        let mut map = self.per_family.lock().unwrap_or_else(|p| p.into_inner());
        // A peer that writes on ever new keys (`.../bid/x1`, `.../bid/x2`,
        // ...) gets one shared family past the first few: the map stays
        // bounded whatever it sends.
        let family = family(key);
        let family = if map.contains_key(family) || map.len() < MAX_FAMILIES {
            family
        } else {
            OTHER_FAMILY
        };
        let n = map.entry(family.to_string()).or_insert(0);
        *n += 1;
        *n <= 5 || (*n).is_multiple_of(1000)
    }

    /// The number of key families counted, at most [`MAX_FAMILIES`] + 1.
    pub fn families(&self) -> usize {
        self.per_family
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .len()
    }

    pub fn reject(&self, key: &str, why: impl Display) {
        let n = self.dropped.fetch_add(1, Ordering::Relaxed) + 1;
        if self.should_log(key) {
            tracing::warn!("dropped message {n} on {key}: {why}");
        }
    }

    pub fn ignore(&self, key: &str, why: impl Display) {
        let n = self.ignored.fetch_add(1, Ordering::Relaxed) + 1;
        if self.should_log(key) {
            tracing::info!("ignored message {n} on {key}: {why}");
        }
    }

    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    pub fn ignored(&self) -> u64 {
        self.ignored.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drop_accounting_stays_bounded_whatever_the_keys() {
        let drops = Drops::default();
        for i in 0..10_000 {
            drops.reject(&format!("aucmdp/r/bid/x{i}"), "bad");
            drops.ignore(&format!("aucmdp/r/report/{i}"), "late");
        }
        assert_eq!(drops.dropped(), 10_000);
        assert_eq!(drops.ignored(), 10_000);
        // Every `report/<n>` is one family; the `bid/x<i>` keys fill the
        // map up to its bound and then share one entry.
        assert_eq!(drops.families(), MAX_FAMILIES + 1);
    }
}

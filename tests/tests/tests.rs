//! Integration tests: they run the real binaries, as a user would.
//!
//! Build the binaries first (`cargo build --workspace --bins`); the README's
//! test command does.

/// Locating the binaries and running them.
mod support;

/// The `scenario` command line: its output contracts and its errors.
mod cli;

/// `scenario deploy`: the ward, the patient cards, and what a card holds.
mod deploy;

/// The code's layout: no import circles between a crate's modules.
mod layout;

/// Work that cannot fit this machine is refused before it starts.
mod budget;

/// The networked system: `scenario launch`, the router topology,
/// registration, faults and bad input on the wire.
mod network;

/// Every shipped scenario, reduced (one draw, two trials, a small UCT
/// budget), run end to end with its figures.
mod experiments;

/// Sharded sweeps: `--shard K/N` (or the cluster's own index) and
/// `scenario merge`, against the whole run.
mod shard;

/// A fault-injecting TCP proxy: delays and stalls, or a cut at given
/// bytes.
mod proxy;

/// Hosts, latency and partitions on one machine: network namespaces joined
/// by veth pairs, a delaying and stalling TCP proxy, links set down mid-run
/// (ignored unless asked for with `--ignored`: they need root).
mod netns;

/// `scenario soak`: runs back to back under a nemesis that kills and
/// restarts processes, each run checked against its replay.
mod soak;

/// The compose deployment in real containers (docker-compose.yml, the
/// override `scenario deploy` writes, the image): ignored by the ordinary
/// run, `.ci/compose` builds the image and runs them.
mod compose;

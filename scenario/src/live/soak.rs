//! `scenario soak`: the networked system run for a long while under a
//! nemesis that kills and restarts its processes, with every run checked
//! against the ground truth and every process's memory watched.
//!
//! Runs are back to back: a run ends as soon as every patient is discharged
//! (each patient's pathway completes), usually far sooner than the horizon
//! (scenarios/soak.toml at N = 10: about 20 of its 1000 steps), so one run
//! cannot fill a soak. (A patient whose regret stays zero may wait for its
//! last resources until near the horizon, which bounds the run: in
//! soak.toml's draw 0 at N = 50, patient 47 gets its last grant at step
//! 4992 of 5000 whatever the trial.) The soak makes
//! trial 0, 1, 2, ... of draw 0 (wrapping at the scenario's `trials`), each
//! its own run id, until the time is up, then finishes the run under way.
//!
//! Each run is deployed like `scenario launch` deploys (`deploy::build`,
//! `deploy::write`: a private temporary directory with the run's
//! credentials) and runs through a `scenario router` child process that
//! enforces that deployment's router.json5 on a free loopback port (a new
//! router per run: the users file changes with every deployment), with the
//! auctioneer as its client (`--log` in the run's directory,
//! `--wait-collector`, round and report deadlines of `--round-timeout-ms`,
//! 5 s by default, a 20 s grace period), N agents (20 s grace period) and this process's [`Collector`].
//!
//! Every ward runs, the paper's and those beyond it (copies, durations,
//! partial orders, named conditions, arrivals), and on the paper's ward
//! every belief mode (the deployment carries the trial's `beliefs`, and the
//! replay learns or calibrates as the agents do). A patient's agent process
//! starts as `scenario launch` starts it: those arriving at step 0 at the
//! run's start, each later one once the log (read as it grows) shows the
//! run at the step before its arrival, so that it registers in the middle
//! of the run; none is started while a fault's process is down (the router or the
//! auctioneer killed and not yet started again), and a resumed auctioneer
//! (whose log only grows) cannot move the count back. A run whose log
//! finishes before some later patient's process was started fails check
//! (1), naming the patients: the auctioneer waits for a patient at its
//! arrival (its join timeout), so a finished run has started them all.
//!
//! The nemesis, seeded, injects a fault every `fault_every` (jittered by
//! ±50 %) while a run is under way (from its first logged allocation to
//! its finish record; a fault due earlier waits, and one fault is
//! recovered before the next is injected, and none is injected while a
//! started process is down). The kinds come in cycles, each a
//! seeded shuffle of {agent, auctioneer, router}, so that every kind occurs
//! once in every three faults. A fault SIGKILLs the process (for an agent,
//! a patient drawn among those whose process was started, that have
//! arrived, whose own horizon goes on and who are not yet discharged: never
//! an agent not yet started), waits a seeded downtime
//! of 200–1000 ms (well within the grace period), and starts it again with
//! the same arguments: the router on the same endpoint, the auctioneer with
//! the same ward and log (it resumes), the agent with the same card (it
//! rejoins). A fault's recovery time runs from the kill until the log holds
//! one more `allocation` record than it held at the kill (the log file is
//! polled every 20 ms), or until the run finishes. Only a record in which
//! some patient took part (an `active` patient not `withdrawn`) counts: a
//! step closed with every patient withdrawn (a router away for longer than
//! a round deadline) is the fault itself, not its recovery.
//!
//! At the end of each run three checks, any failure naming the run, the
//! check and the values: (1) the log parses with [`Journal::parse`] (every
//! step once, no gap), its finish record is `complete` and no patient
//! departed, and every patient's process was started; (2) the collector's
//! totals (each patient's rewards summed from its reports from its arrival
//! on, as `launch` sums them) and the log's allocations equal
//! [`replay::replay`]'s outcome, the rewards bit for bit; (3) every process
//! exited 0 (a killed process's restarted copy in its place); (4) for a run
//! whose every fault's downtime was shorter than the round deadline (with
//! the default 5 s deadline, every run: the downtimes are at most 1 s), the
//! collector's totals and the log's allocations equal the simulator's
//! outcome of the same trial, bit for bit: a blip changes no patient's
//! outcome (docs/network.md "Failures"). The report says how many runs
//! check (4) covered. A failed run's directory is kept for inspection.
//!
//! Memory: every process's resident set (`VmRSS`) is sampled about every
//! 500 ms, and each process life (from its start to its exit or kill)
//! keeps its peak. Per role, the mean peak of the lives that ended in the
//! soak's first minute is compared with that of the lives that ended in its
//! last minute (a window is stretched to the whole first or last run when
//! that run took longer than a minute, so that each holds the lives of a
//! whole run and not only the nemesis's kills); for a soak of at least 3
//! minutes, growth above 10 % fails.

use crate::config::method::Method;
use crate::live::collect::Collector;
use crate::live::deploy::{self, TrustOptions};
use crate::live::launch::free_port;
use crate::live::log::LogTail;
use crate::live::procs::{binary, Proc};
use crate::live::replay;
use crate::live::trust::Role;
use crate::sim::simulate::{Simulator, TrialOutcome};
use crate::world::trial::{FlagError, Sizes, Trial};
use crate::Scenario;
use auctioneer::journal::Journal;
use auctioneer::Mechanism;
use net::{Mode, ZenohArgs};
use protocol::keys::{Keys, RunId};
use protocol::PatientId;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The grace period of the auctioneer and the agents.
pub const GRACE_MS: u64 = 20_000;
/// The auctioneer's round and report timeouts, by default: longer than
/// every fault's downtime and its recovery, so that every run is checked
/// against the simulator (a fault shorter than a round deadline changes no
/// patient's outcome).
pub const ROUND_TIMEOUT_MS: u64 = 5_000;
/// A fault's downtime, in milliseconds: well within the grace period.
pub const DOWNTIME_MS: std::ops::RangeInclusive<u64> = 200..=1_000;
/// How often each process's resident set is sampled.
const RSS_EVERY: Duration = Duration::from_millis(500);
/// How often the processes and the log are polled.
const POLL: Duration = Duration::from_millis(20);
/// How long the router has to exit after SIGTERM.
const ROUTER_STOP: Duration = Duration::from_secs(10);
/// The youngest a router is stopped at: `scenario router` handles SIGTERM
/// only once its session is open (about 500 ms after its start), and dies
/// of a SIGTERM before that.
const ROUTER_SETTLE: Duration = Duration::from_secs(2);
/// The memory of a soak at least this long is checked.
pub const MEMORY_CHECK_MIN: Duration = Duration::from_secs(180);
/// The largest growth of the mean peak resident set allowed.
pub const MEMORY_GROWTH_MAX: f64 = 1.10;
const MINUTE: Duration = Duration::from_secs(60);

/// One soak.
#[derive(Clone, Debug)]
pub struct SoakConfig {
    /// The scenario file, for error messages.
    pub file: PathBuf,
    pub scenario: Scenario,
    /// The sizes (`--patients`, and the swept ones).
    pub sizes: Sizes,
    /// How long to start new runs for.
    pub duration: Duration,
    pub mechanism: Mechanism,
    /// The nemesis's seed.
    pub seed: u64,
    /// The mean time between faults; `None`: no nemesis.
    pub fault_every: Option<Duration>,
    /// The longest one run may take before it is abandoned (a failure).
    pub run_timeout: Duration,
    /// The auctioneer's round and report deadlines. A run whose faults
    /// were all shorter is checked against the simulator too.
    pub round_timeout: Duration,
    /// The directory holding the `scenario`, `agent` and `auctioneer`
    /// binaries.
    pub bin_dir: PathBuf,
}

/// The process a fault kills, and the role a memory figure is of.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Kind {
    Agent,
    Auctioneer,
    Router,
}

impl Kind {
    pub const ALL: [Kind; 3] = [Kind::Agent, Kind::Auctioneer, Kind::Router];

    pub fn name(self) -> &'static str {
        match self {
            Kind::Agent => "agent",
            Kind::Auctioneer => "auctioneer",
            Kind::Router => "router",
        }
    }
}

/// Recovery times of one kind of fault.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Recovery {
    pub count: usize,
    pub p50_ms: u64,
    pub p99_ms: u64,
    pub max_ms: u64,
}

/// One role's memory: the mean peak resident set of the process lives that
/// ended in the soak's first minute and in its last.
#[derive(Clone, Debug, PartialEq)]
pub struct RoleMemory {
    pub first_minute_kib: Option<f64>,
    pub first_minute_lives: usize,
    pub last_minute_kib: Option<f64>,
    pub last_minute_lives: usize,
    /// Last over first.
    pub growth: Option<f64>,
}

/// One run of the soak.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// The run's index in the soak (0, 1, ...).
    pub index: u32,
    pub run: String,
    pub trial: u32,
    /// Steps logged.
    pub steps: u32,
    pub seconds: f64,
    pub faults: BTreeMap<Kind, u32>,
    /// Patients arriving after step 0, whose processes start mid-run.
    pub late_patients: u32,
    /// Of those, the ones that took part in some logged step (an `active`
    /// patient of the log): registered in the middle of the run.
    pub late_joined: u32,
    /// The failed checks, each naming the run, the check and the values.
    pub failures: Vec<String>,
    /// Where a failed run's directory (deployment, log, every process's
    /// stderr) was kept.
    pub kept: Option<PathBuf>,
    /// The longest downtime of the run's faults.
    pub longest_fault_ms: Option<u64>,
    /// Whether every fault was shorter than a round deadline, so that the
    /// run was checked against the simulator (check 4).
    pub simulate_checked: bool,
}

/// What a soak found.
#[derive(Clone, Debug, PartialEq)]
pub struct SoakReport {
    pub scenario: String,
    pub patients: u32,
    pub mechanism: String,
    /// The belief mode (`paper`, `learned`, `calibrated`).
    pub beliefs: String,
    pub seed: u64,
    pub fault_every_ms: u64,
    /// The soak's length, the run under way at the end included.
    pub minutes: f64,
    pub runs: Vec<RunSummary>,
    /// Steps logged, over every run.
    pub steps: u64,
    pub faults: BTreeMap<Kind, u32>,
    /// Patients arriving after step 0, over every run.
    pub late_patients: u64,
    /// Of those, the ones that registered mid-run and took part.
    pub late_joined: u64,
    /// Every fault's recovery time, in milliseconds, by kind.
    pub recovery_ms: BTreeMap<Kind, Vec<u64>>,
    pub memory: BTreeMap<Kind, RoleMemory>,
    /// Whether the memory was checked (a soak of at least 3 minutes).
    pub memory_checked: bool,
    /// Every failed check.
    pub failures: Vec<String>,
    /// The round deadline the runs had.
    pub round_timeout_ms: u64,
}

impl SoakReport {
    /// How many runs were checked against the simulator.
    pub fn simulate_checked(&self) -> usize {
        self.runs.iter().filter(|r| r.simulate_checked).count()
    }

    pub fn recovery(&self, kind: Kind) -> Option<Recovery> {
        let times = self.recovery_ms.get(&kind)?;
        let mut sorted = times.clone();
        sorted.sort_unstable();
        Some(Recovery {
            count: sorted.len(),
            p50_ms: percentile(&sorted, 0.50)?,
            p99_ms: percentile(&sorted, 0.99)?,
            max_ms: *sorted.last()?,
        })
    }

    /// The soak as one JSON document.
    pub fn to_json(&self) -> serde_json::Value {
        use serde_json::{json, Map, Value};
        let by_kind = |f: &dyn Fn(Kind) -> Value| -> Value {
            Value::Object(
                Kind::ALL
                    .iter()
                    .map(|&k| (k.name().to_string(), f(k)))
                    .collect::<Map<String, Value>>(),
            )
        };
        json!({
            "scenario": self.scenario,
            "patients": self.patients,
            "mechanism": self.mechanism,
            "beliefs": self.beliefs,
            "seed": self.seed,
            "fault_every_ms": self.fault_every_ms,
            "minutes": self.minutes,
            "runs": self.runs.len(),
            "round_timeout_ms": self.round_timeout_ms,
            "checked_against_simulate": self.simulate_checked(),
            "steps": self.steps,
            "faults": by_kind(&|k| json!(self.faults.get(&k).copied().unwrap_or(0))),
            "late_patients": self.late_patients,
            "late_joined": self.late_joined,
            "recovery_ms": by_kind(&|k| match self.recovery(k) {
                Some(r) => json!({"count": r.count, "p50": r.p50_ms, "p99": r.p99_ms, "max": r.max_ms}),
                None => json!({"count": 0, "p50": null, "p99": null, "max": null}),
            }),
            "memory": {
                "checked": self.memory_checked,
                "note": if self.memory_checked {
                    Value::Null
                } else {
                    json!("not checked: the soak is shorter than 3 minutes")
                },
                "roles": by_kind(&|k| {
                    let m = self.memory.get(&k);
                    json!({
                        "first_minute_kib": m.and_then(|m| m.first_minute_kib),
                        "first_minute_lives": m.map_or(0, |m| m.first_minute_lives),
                        "last_minute_kib": m.and_then(|m| m.last_minute_kib),
                        "last_minute_lives": m.map_or(0, |m| m.last_minute_lives),
                        "growth": m.and_then(|m| m.growth),
                    })
                }),
            },
            "failures": self.failures,
            "run_list": self.runs.iter().map(|r| json!({
                "run": r.run,
                "trial": r.trial,
                "steps": r.steps,
                "seconds": r.seconds,
                "faults": by_kind(&|k| json!(r.faults.get(&k).copied().unwrap_or(0))),
                "late_patients": r.late_patients,
                "late_joined": r.late_joined,
                "longest_fault_ms": r.longest_fault_ms,
                "checked_against_simulate": r.simulate_checked,
                "failures": r.failures,
                "kept": r.kept.as_ref().map(|p| p.display().to_string()),
            })).collect::<Vec<_>>(),
        })
    }

    /// The soak as lines of text.
    pub fn summary(&self) -> String {
        let mut out = String::new();
        let mut line = |s: String| {
            out.push_str(&s);
            out.push('\n');
        };
        line(format!(
            "soak of {}: N = {}, {}, beliefs {}, nemesis seed {}, a fault every ~{} ms",
            self.scenario,
            self.patients,
            self.mechanism,
            self.beliefs,
            self.seed,
            self.fault_every_ms
        ));
        line(format!(
            "minutes {:.2}, runs {}, steps {}",
            self.minutes,
            self.runs.len(),
            self.steps
        ));
        if self.late_patients > 0 {
            line(format!(
                "later arrivals: {} patients arrived after step 0, {} of them registered mid-run and took part",
                self.late_patients, self.late_joined
            ));
        }
        line(format!(
            "faults: {}",
            Kind::ALL
                .map(|k| format!("{} {}", k.name(), self.faults.get(&k).unwrap_or(&0)))
                .join(", ")
        ));
        for k in Kind::ALL {
            line(match self.recovery(k) {
                Some(r) => format!(
                    "recovery {}: p50 {} ms, p99 {} ms, max {} ms ({} faults)",
                    k.name(),
                    r.p50_ms,
                    r.p99_ms,
                    r.max_ms,
                    r.count
                ),
                None => format!("recovery {}: no fault", k.name()),
            });
        }
        let kib = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.0}"));
        for k in Kind::ALL {
            let Some(m) = self.memory.get(&k) else {
                continue;
            };
            line(format!(
                "memory {}: mean peak RSS first minute {} KiB ({} lives), last minute {} KiB ({} lives), growth {}",
                k.name(),
                kib(m.first_minute_kib),
                m.first_minute_lives,
                kib(m.last_minute_kib),
                m.last_minute_lives,
                m.growth.map_or("-".to_string(), |g| format!("{g:.3}"))
            ));
        }
        if !self.memory_checked {
            line("memory: not checked (the soak is shorter than 3 minutes)".to_string());
        }
        line(format!(
            "checked against simulate: {} of {} runs (those whose every fault was shorter than the {} ms round deadline)",
            self.simulate_checked(),
            self.runs.len(),
            self.round_timeout_ms
        ));
        if self.failures.is_empty() {
            line("checks: every run passed".to_string());
        } else {
            line(format!("checks: {} failed", self.failures.len()));
            for f in &self.failures {
                line(format!("  {f}"));
            }
        }
        out
    }
}

/// The nearest-rank percentile of sorted values.
fn percentile(sorted: &[u64], q: f64) -> Option<u64> {
    if sorted.is_empty() {
        return None;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

/// Every process life's peak resident set, and when it ended.
#[derive(Debug)]
struct Ledger {
    start: Instant,
    lives: Vec<(Kind, u64, Duration)>,
}

impl Ledger {
    fn ended(&mut self, kind: Kind, peak_kib: u64) {
        // A life that ended before its first sample says nothing.
        if peak_kib > 0 {
            self.lives.push((kind, peak_kib, self.start.elapsed()));
        }
    }

    /// The first window is the first minute, or the first run if it took
    /// longer; the last, the last minute, or the last run if it took
    /// longer: each window holds at least one run's lives from start to
    /// end, not only the nemesis's kills.
    fn memory(
        &self,
        total: Duration,
        first_run_end: Duration,
        last_run_start: Duration,
    ) -> BTreeMap<Kind, RoleMemory> {
        let mean = |kind: Kind, keep: &dyn Fn(Duration) -> bool| -> (Option<f64>, usize) {
            let peaks: Vec<u64> = self
                .lives
                .iter()
                .filter(|(k, _, at)| *k == kind && keep(*at))
                .map(|(_, p, _)| *p)
                .collect();
            let mean =
                (!peaks.is_empty()).then(|| peaks.iter().sum::<u64>() as f64 / peaks.len() as f64);
            (mean, peaks.len())
        };
        let first_until = MINUTE.max(first_run_end);
        let last_from = total.saturating_sub(MINUTE).min(last_run_start);
        Kind::ALL
            .into_iter()
            .map(|k| {
                let (first, nf) = mean(k, &|at| at <= first_until);
                let (last, nl) = mean(k, &|at| at >= last_from);
                let growth = first.zip(last).map(|(f, l)| l / f);
                (
                    k,
                    RoleMemory {
                        first_minute_kib: first,
                        first_minute_lives: nf,
                        last_minute_kib: last,
                        last_minute_lives: nl,
                        growth,
                    },
                )
            })
            .collect()
    }
}

/// One process of a run: the supervisor's [`Proc`] (started again with
/// the same arguments after each kill), with the role its faults and its
/// memory count under. Each life's peak resident set goes into the ledger
/// when the life ends, however it ends.
#[derive(Debug)]
struct Member {
    kind: Kind,
    proc: Proc,
}

impl Member {
    /// Each life's stderr goes to a file in `logs`, for check (3)'s message
    /// and a failed run's kept directory.
    fn new(kind: Kind, name: String, program: &Path, args: Vec<OsString>, logs: &Path) -> Member {
        let mut proc = Proc::new(name, program);
        proc.args(args).stderr_in(logs);
        Member { kind, proc }
    }

    /// `act` on the process; a life it ended goes into the ledger.
    fn noting<T>(&mut self, ledger: &mut Ledger, act: impl FnOnce(&mut Proc) -> T) -> T {
        let was_running = self.proc.running();
        let out = act(&mut self.proc);
        if was_running && !self.proc.running() {
            ledger.ended(self.kind, self.proc.peak_kib());
        }
        out
    }

    fn poll(&mut self, ledger: &mut Ledger) {
        self.noting(ledger, |p| {
            p.poll();
        });
    }

    fn kill(&mut self, ledger: &mut Ledger) {
        self.noting(ledger, Proc::kill);
    }

    fn terminate(&mut self, patience: Duration, ledger: &mut Ledger) -> bool {
        self.noting(ledger, |p| p.terminate(patience))
    }
}

/// The run's processes are a `Vec<Member>`: the router, the auctioneer,
/// then agent 0, 1, ... Whatever still runs when it is dropped is killed
/// (by each [`Proc`]).
const ROUTER: usize = 0;
const AUCTIONEER: usize = 1;
const FIRST_AGENT: usize = 2;

/// A fault under way.
#[derive(Debug)]
struct Fault {
    kind: Kind,
    member: usize,
    killed_at: Instant,
    allocations_at_kill: u32,
    taken_part_at_kill: u32,
    restart_at: Instant,
    restarted: bool,
    recovered_at: Option<Instant>,
}

/// The seeded nemesis.
#[derive(Debug)]
struct Nemesis {
    rng: ChaCha8Rng,
    every: Option<Duration>,
    next_due: Instant,
    /// The rest of the current cycle of kinds, taken from the back.
    cycle: Vec<Kind>,
    pending: Option<Fault>,
    faults: BTreeMap<Kind, u32>,
    recovery_ms: BTreeMap<Kind, Vec<u64>>,
    /// The downtimes of the faults of the run under way.
    run_downs: Vec<Duration>,
}

impl Nemesis {
    fn new(seed: u64, every: Option<Duration>) -> Nemesis {
        let mut nemesis = Nemesis {
            rng: ChaCha8Rng::seed_from_u64(seed),
            every,
            next_due: Instant::now(),
            cycle: Vec::new(),
            pending: None,
            faults: BTreeMap::new(),
            recovery_ms: BTreeMap::new(),
            run_downs: Vec::new(),
        };
        nemesis.next_due = Instant::now() + nemesis.interval();
        nemesis
    }

    /// The time to the next fault: `every`, jittered by ±50 %.
    fn interval(&mut self) -> Duration {
        match self.every {
            Some(every) => every.mul_f64(self.rng.random_range(0.5..=1.5)),
            None => Duration::MAX,
        }
    }

    fn next_kind(&mut self) -> Kind {
        if self.cycle.is_empty() {
            self.cycle = Kind::ALL.to_vec();
            self.cycle.shuffle(&mut self.rng);
        }
        self.cycle.pop().expect("a cycle holds every kind")
    }

    fn record(&mut self, fault: &Fault, at: Instant) {
        let ms = at.saturating_duration_since(fault.killed_at).as_millis() as u64;
        self.recovery_ms.entry(fault.kind).or_default().push(ms);
    }

    /// One look at the run: restart what is due, note a recovery, inject
    /// the next fault when it is due and the run is under way.
    fn tick(
        &mut self,
        members: &mut [Member],
        ward: &protocol::ward::Ward,
        tail: &mut LogTail,
        ledger: &mut Ledger,
        run_faults: &mut BTreeMap<Kind, u32>,
        may_inject: bool,
    ) -> anyhow::Result<()> {
        let now = Instant::now();
        if let Some(f) = &mut self.pending {
            if f.recovered_at.is_none()
                && (tail.taken_part() > f.taken_part_at_kill || tail.finished())
            {
                f.recovered_at = Some(now);
                tracing::debug!(
                    "{} recovered after {:?}: {} allocations (finished: {})",
                    members[f.member].proc.name(),
                    now - f.killed_at,
                    tail.allocations(),
                    tail.finished()
                );
            }
            if !f.restarted && now >= f.restart_at {
                members[f.member].proc.start()?;
                f.restarted = true;
                tracing::debug!(
                    "{} restarted after {:?}",
                    members[f.member].proc.name(),
                    now - f.killed_at
                );
            }
            if let (true, Some(at)) = (f.restarted, f.recovered_at) {
                if let Some(f) = self.pending.take() {
                    self.record(&f, at);
                }
            }
            return Ok(());
        }
        if self.every.is_none()
            || !may_inject
            || now < self.next_due
            || tail.allocations() == 0
            || tail.finished()
            || !members
                .iter()
                .all(|m| m.proc.lives() == 0 || m.proc.running())
        {
            return Ok(());
        }
        let kind = self.next_kind();
        let member = match kind {
            Kind::Router => ROUTER,
            Kind::Auctioneer => AUCTIONEER,
            Kind::Agent => {
                // Started, arrived at the step under way and within its own
                // horizon, not discharged: never an agent not yet started.
                let candidates: Vec<usize> = (FIRST_AGENT..members.len())
                    .filter(|&i| {
                        let p = (i - FIRST_AGENT) as PatientId;
                        members[i].proc.running()
                            && ward.is_due(p, tail.allocations())
                            && !tail.discharged().contains(&p)
                    })
                    .collect();
                if candidates.is_empty() {
                    self.cycle.push(kind);
                    return Ok(());
                }
                candidates[self.rng.random_range(0..candidates.len())]
            }
        };
        // The log as it stands at the kill; a run that has just finished
        // is not under way any more.
        tail.refresh();
        if tail.finished() {
            self.cycle.push(kind);
            return Ok(());
        }
        let (allocations_at_kill, taken_part_at_kill) = (tail.allocations(), tail.taken_part());
        members[member].kill(ledger);
        let killed_at = Instant::now();
        let down = Duration::from_millis(self.rng.random_range(DOWNTIME_MS));
        tracing::debug!(
            "killed {} at {allocations_at_kill} allocations, down for {down:?}",
            members[member].proc.name()
        );
        *self.faults.entry(kind).or_default() += 1;
        *run_faults.entry(kind).or_default() += 1;
        self.run_downs.push(down);
        self.pending = Some(Fault {
            kind,
            member,
            killed_at,
            allocations_at_kill,
            taken_part_at_kill,
            restart_at: killed_at + down,
            restarted: false,
            recovered_at: None,
        });
        self.next_due = killed_at + self.interval();
        Ok(())
    }

    /// At the end of a run: a fault still pending recovered when the run
    /// finished, or never.
    fn end_run(&mut self, tail: &LogTail, run: &str) -> Option<String> {
        let f = self.pending.take()?;
        match f.recovered_at {
            Some(at) if f.restarted => {
                self.record(&f, at);
                None
            }
            _ if f.restarted && tail.finished() => {
                self.record(&f, Instant::now());
                None
            }
            _ => Some(format!(
                "run {run}: the {} fault at allocation {} never recovered ({} allocations logged, {})",
                f.kind.name(),
                f.allocations_at_kill,
                tail.allocations(),
                if f.restarted {
                    "restarted"
                } else {
                    "not restarted"
                }
            )),
        }
    }
}

/// What the soak shares across runs.
struct Soak<'a> {
    config: &'a SoakConfig,
    scenario_bin: PathBuf,
    agent_bin: PathBuf,
    auctioneer_bin: PathBuf,
    runtime: tokio::runtime::Runtime,
    nemesis: Nemesis,
    ledger: Ledger,
    /// No new fault from then on: the soak is over, the last run finishes.
    stop_faults: Instant,
    /// The simulator's outcome of each trial index, for check (4).
    simulated: BTreeMap<u32, TrialOutcome>,
}

/// Runs the soak; `progress` is told of every run as it ends.
pub fn run(
    config: &SoakConfig,
    progress: &mut dyn FnMut(&RunSummary),
) -> anyhow::Result<SoakReport> {
    let beliefs = crate::world::trial::point(&config.file, &config.scenario, config.sizes)?
        .beliefs
        .name()
        .to_string();
    let start = Instant::now();
    let mut soak = Soak {
        config,
        scenario_bin: binary(&config.bin_dir, "scenario")?,
        agent_bin: binary(&config.bin_dir, "agent")?,
        auctioneer_bin: binary(&config.bin_dir, "auctioneer")?,
        runtime: net::runtime(1)?,
        nemesis: Nemesis::new(config.seed, config.fault_every),
        ledger: Ledger {
            start,
            lives: Vec::new(),
        },
        stop_faults: start + config.duration,
        simulated: BTreeMap::new(),
    };
    let mut runs = Vec::new();
    let mut index = 0;
    let (mut first_run_end, mut last_run_start) = (None, Duration::ZERO);
    while start.elapsed() < config.duration {
        last_run_start = start.elapsed();
        let summary = soak.run_one(index)?;
        first_run_end.get_or_insert_with(|| start.elapsed());
        progress(&summary);
        runs.push(summary);
        index += 1;
    }
    let total = start.elapsed();
    let memory = soak
        .ledger
        .memory(total, first_run_end.unwrap_or(total), last_run_start);
    let memory_checked = config.duration >= MEMORY_CHECK_MIN;
    let mut failures: Vec<String> = runs.iter().flat_map(|r| r.failures.clone()).collect();
    if memory_checked {
        for (kind, m) in &memory {
            match m.growth {
                Some(g) if g > MEMORY_GROWTH_MAX => failures.push(format!(
                    "memory: the {} processes' mean peak RSS grew from {:.0} KiB (first minute, {} lives) to {:.0} KiB (last minute, {} lives): {g:.3}x, more than {MEMORY_GROWTH_MAX}x",
                    kind.name(),
                    m.first_minute_kib.unwrap_or(0.0),
                    m.first_minute_lives,
                    m.last_minute_kib.unwrap_or(0.0),
                    m.last_minute_lives
                )),
                Some(_) => {}
                None => failures.push(format!(
                    "memory: no {} process life ended in the {} minute: cannot compare",
                    kind.name(),
                    if m.first_minute_kib.is_none() { "first" } else { "last" }
                )),
            }
        }
    }
    Ok(SoakReport {
        scenario: config.scenario.name.clone(),
        patients: config.sizes.patients,
        mechanism: config.mechanism.name().to_string(),
        beliefs,
        seed: config.seed,
        fault_every_ms: config.fault_every.map_or(0, |d| d.as_millis() as u64),
        minutes: total.as_secs_f64() / 60.0,
        steps: runs.iter().map(|r| u64::from(r.steps)).sum(),
        late_patients: runs.iter().map(|r| u64::from(r.late_patients)).sum(),
        late_joined: runs.iter().map(|r| u64::from(r.late_joined)).sum(),
        runs,
        faults: soak.nemesis.faults.clone(),
        recovery_ms: soak.nemesis.recovery_ms.clone(),
        memory,
        memory_checked,
        failures,
        round_timeout_ms: config.round_timeout.as_millis() as u64,
    })
}

impl Soak<'_> {
    fn run_one(&mut self, index: u32) -> anyhow::Result<RunSummary> {
        let config = self.config;
        let started = Instant::now();
        let trial_index = index % config.scenario.trials.max(1);
        let trial = Trial::resolve(
            &config.file,
            config.scenario.clone(),
            config.sizes,
            0,
            trial_index,
        )?;
        let run_name = format!("soak-{}-{index}", std::process::id());
        let run = RunId::new(&run_name)
            .map_err(|e| FlagError(format!("the soak's run id {run_name}: {e}")))?;
        let deployment = deploy::build(
            &trial,
            config.mechanism,
            run.clone(),
            &[],
            &TrustOptions {
                collector: true,
                tls_hosts: None,
                second_router: None,
            },
        )?;
        let dir = tempfile::Builder::new()
            .prefix("aucmdp-soak-")
            .tempdir()
            .map_err(|e| anyhow::anyhow!("creating a private directory for run {run}: {e}"))?;
        let written = deploy::write(&deployment, &dir.path().join("deploy"))?;
        let logs = dir.path().join("stderr");
        std::fs::create_dir(&logs)
            .map_err(|e| anyhow::anyhow!("creating {}: {e}", logs.display()))?;
        let log = dir.path().join("allocations.jsonl");
        let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
        let os = |v: &[&dyn AsRef<std::ffi::OsStr>]| -> Vec<OsString> {
            v.iter().map(|a| a.as_ref().to_os_string()).collect()
        };
        let grace = GRACE_MS.to_string();
        let timeout = config.round_timeout.as_millis().to_string();
        self.nemesis.run_downs.clear();
        let n = config.sizes.patients as usize;
        let mut members: Vec<Member> = Vec::with_capacity(n + 2);
        members.push(Member::new(
            Kind::Router,
            "the router".to_string(),
            &self.scenario_bin,
            os(&[
                &"router",
                &"--zenoh-config",
                &written.router,
                &"--listen",
                &endpoint,
            ]),
            &logs,
        ));
        members.push(Member::new(
            Kind::Auctioneer,
            "the auctioneer".to_string(),
            &self.auctioneer_bin,
            os(&[
                &"--ward",
                &written.ward,
                &"--log",
                &log,
                &"--wait-collector",
                &"--round-timeout-ms",
                &timeout,
                &"--report-timeout-ms",
                &timeout,
                &"--grace-ms",
                &grace,
                &"--zenoh-config",
                &written.zenoh_config(&Role::Auctioneer),
                &"--connect",
                &endpoint,
            ]),
            &logs,
        ));
        for (i, card) in written.cards.iter().enumerate() {
            members.push(Member::new(
                Kind::Agent,
                format!("agent {i}"),
                &self.agent_bin,
                os(&[
                    &"--card",
                    card,
                    &"--zenoh-config",
                    &written.zenoh_config(&Role::Patient(i as u32)),
                    &"--grace-ms",
                    &grace,
                    &"--connect",
                    &endpoint,
                ]),
                &logs,
            ));
        }
        members[ROUTER].proc.start()?;
        members[AUCTIONEER].proc.start()?;
        let keys = Keys::new(&run);
        let collector_config = written.zenoh_config(&Role::Collector);
        let (session, collector) = self.runtime.block_on(async {
            let args = ZenohArgs::client(&endpoint).with_config(collector_config);
            let session = net::open(&args, Mode::Client).await?;
            let collector = Collector::start(&session, &keys, &deployment.ward).await?;
            anyhow::Ok((session, collector))
        })?;
        // A patient's process starts when the patient arrives, as `launch`
        // starts it: those arriving at step 0 now, each later one once the
        // log holds the steps before the one before its arrival. Arrivals
        // are in patient order.
        let ward = &deployment.ward;
        let arrivals: Vec<u32> = (0..n as u32).map(|p| ward.arrival_of(p)).collect();
        let mut next_agent = 0;
        while next_agent < n && arrivals[next_agent] == 0 {
            members[FIRST_AGENT + next_agent].proc.start()?;
            next_agent += 1;
        }

        let mut tail = LogTail::new(&log);
        let mut run_faults = BTreeMap::new();
        let mut sampled = Instant::now();
        for m in &mut members {
            m.proc.sample();
        }
        let mut timed_out = false;
        loop {
            for m in &mut members {
                m.poll(&mut self.ledger);
            }
            if sampled.elapsed() >= RSS_EVERY {
                sampled = Instant::now();
                for m in &mut members {
                    m.proc.sample();
                }
            }
            tail.refresh();
            // Not while a fault's process is down: a later patient's first
            // start meets a router and an auctioneer that are there.
            if self.nemesis.pending.as_ref().is_none_or(|f| f.restarted) {
                while next_agent < n && arrivals[next_agent] <= tail.allocations() + 1 {
                    members[FIRST_AGENT + next_agent].proc.start()?;
                    tracing::debug!(
                        "agent {next_agent} started at {} allocations (arrival {})",
                        tail.allocations(),
                        arrivals[next_agent]
                    );
                    next_agent += 1;
                }
            }
            self.nemesis.tick(
                &mut members,
                ward,
                &mut tail,
                &mut self.ledger,
                &mut run_faults,
                Instant::now() < self.stop_faults,
            )?;
            let restart_due = self.nemesis.pending.as_ref().is_some_and(|f| !f.restarted);
            if !restart_due && members[AUCTIONEER..].iter().all(|m| !m.proc.running()) {
                break;
            }
            if started.elapsed() > config.run_timeout {
                timed_out = true;
                break;
            }
            std::thread::sleep(POLL);
        }
        tail.refresh();
        let mut failures = Vec::new();
        if let Some(f) = self.nemesis.end_run(&tail, &run_name) {
            failures.push(f);
        }
        if timed_out {
            failures.push(format!(
                "run {run_name}: did not finish within {} s ({} allocations logged)",
                config.run_timeout.as_secs(),
                tail.allocations()
            ));
            for m in &mut members[AUCTIONEER..] {
                m.kill(&mut self.ledger);
            }
        }

        // (1) The log.
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        let journal = match Journal::parse(&text) {
            Ok(j) => Some(j),
            Err(e) => {
                failures.push(format!(
                    "run {run_name}: check 1 (the log parses, every step once): {}: {e}",
                    log.display()
                ));
                None
            }
        };
        if let Some(j) = &journal {
            match &j.finish {
                None => failures.push(format!(
                    "run {run_name}: check 1 (the log is complete): no finish record after {} steps",
                    j.logged()
                )),
                Some(f) if !f.complete => failures.push(format!(
                    "run {run_name}: check 1 (the log is complete): the finish record says complete = false after {} steps: {}",
                    f.steps,
                    f.reason.as_deref().unwrap_or("no reason given")
                )),
                Some(_) => {}
            }
            let departed = j.departed();
            if !departed.is_empty() {
                failures.push(format!(
                    "run {run_name}: check 1 (no patient lost): departed (patient, step) {departed:?}"
                ));
            }
        }
        // The auctioneer waits for a patient at its arrival: a run that
        // ended with some patient's process never started did not finish
        // as it should (whatever the log says of it, the other checks say
        // too).
        if next_agent < n {
            failures.push(format!(
                "run {run_name}: check 1 (every patient took part): agents {next_agent}..{n} were never started: the log holds {} steps, short of step {}, the step before patient {next_agent}'s arrival (step {})",
                tail.allocations(),
                arrivals[next_agent].saturating_sub(1),
                arrivals[next_agent]
            ));
        }
        let steps = journal.as_ref().map_or(tail.allocations(), Journal::logged);
        let late: Vec<PatientId> = (0..n as PatientId)
            .filter(|&p| arrivals[p as usize] > 0)
            .collect();
        let late_joined = journal.as_ref().map_or(0, |j| {
            late.iter()
                .filter(|p| j.steps.iter().any(|s| s.active.contains(p)))
                .count() as u32
        });

        // (2) The collector's totals against the replay.
        let totals = collector.totals(n, steps);
        drop(collector);
        self.runtime.block_on(async {
            let _ = session.close().await;
        });
        if let Some(j) = &journal {
            failures.extend(
                check_replay(j, &deployment, &totals).into_iter().map(|f| {
                    format!("run {run_name}: check 2 (collector and log equal replay): {f}")
                }),
            );
        }

        // (4) Every fault shorter than a round deadline: the run is the
        // simulator's, grants and rewards bit for bit.
        let longest = self.nemesis.run_downs.iter().max().copied();
        let simulate_checked =
            journal.is_some() && longest.is_none_or(|d| d < config.round_timeout);
        if let (true, Some(j)) = (simulate_checked, &journal) {
            let expected = self.simulated(&trial, trial_index)?;
            failures.extend(check_simulate(j, &totals, expected).into_iter().map(|f| {
                format!(
                    "run {run_name}: check 4 (faults shorter than a round deadline: equal to simulate): {f}"
                )
            }));
        }

        // (3) Every process exited 0; the router is stopped last.
        if let Some(started) = members[ROUTER].proc.started_at() {
            std::thread::sleep(ROUTER_SETTLE.saturating_sub(started.elapsed()));
        }
        if !members[ROUTER].terminate(ROUTER_STOP, &mut self.ledger) {
            failures.push(format!(
                "run {run_name}: check 3 (every process exited 0): the router did not exit within {} s of SIGTERM",
                ROUTER_STOP.as_secs()
            ));
        }
        for m in &members {
            if let Some(f) = m.proc.failure() {
                failures.push(format!(
                    "run {run_name}: check 3 (every process exited 0): {f}"
                ));
            }
        }
        drop(members);
        let kept = (!failures.is_empty()).then(|| dir.keep());
        Ok(RunSummary {
            index,
            run: run_name,
            trial: trial_index,
            steps,
            seconds: started.elapsed().as_secs_f64(),
            faults: run_faults,
            late_patients: late.len() as u32,
            late_joined,
            failures,
            kept,
            longest_fault_ms: longest.map(|d| d.as_millis() as u64),
            simulate_checked,
        })
    }

    /// The simulator's outcome of the trial (draw 0, as every run of the
    /// soak), computed once per trial index.
    fn simulated(&mut self, trial: &Trial, index: u32) -> anyhow::Result<&TrialOutcome> {
        if !self.simulated.contains_key(&index) {
            let scenario = &trial.scenario;
            let population =
                crate::sim::calibrate::draw(scenario.seed, trial.point, &scenario.ward, trial.draw)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", self.config.file.display()))?;
            let outcome = Simulator::with_uct(scenario.uct).run(
                &population,
                Method::Auction(self.config.mechanism),
                index,
                true,
            )?;
            self.simulated.insert(index, outcome);
        }
        Ok(&self.simulated[&index])
    }
}

/// Check (4): the collector's rewards and the log's allocations against
/// the simulator's outcome of the same trial.
fn check_simulate(
    journal: &Journal,
    totals: &crate::live::collect::Totals,
    expected: &TrialOutcome,
) -> Vec<String> {
    differences(journal, totals, expected, "simulated", "simulator's")
}

/// Where the collector's rewards and the log's allocations differ from
/// `expected` (the rewards bit for bit); `verb` and `whose` name where
/// `expected` came from in the messages.
fn differences(
    journal: &Journal,
    totals: &crate::live::collect::Totals,
    expected: &TrialOutcome,
    verb: &str,
    whose: &str,
) -> Vec<String> {
    let mut failures = Vec::new();
    if expected.rewards.len() != totals.rewards.len() {
        failures.push(format!(
            "{} rewards collected, {} {verb}",
            totals.rewards.len(),
            expected.rewards.len()
        ));
    }
    for (p, (got, want)) in totals.rewards.iter().zip(&expected.rewards).enumerate() {
        if got.to_bits() != want.to_bits() {
            failures.push(format!(
                "patient {p}: collected reward {got:?}, {verb} {want:?}"
            ));
        }
    }
    let allocations = journal.allocations();
    if allocations != expected.allocations {
        let first = allocations
            .iter()
            .zip(&expected.allocations)
            .position(|(a, b)| a != b);
        failures.push(format!(
            "the log's {} grants differ from the {whose} {} (first difference at grant {first:?})",
            allocations.len(),
            expected.allocations.len()
        ));
    }
    failures
}

/// Check (2): the collector's rewards and the log's allocations against
/// [`replay::replay`]'s outcome.
fn check_replay(
    journal: &Journal,
    deployment: &deploy::Deployment,
    totals: &crate::live::collect::Totals,
) -> Vec<String> {
    let replayed = match replay::replay(journal, &deployment.ward, &deployment.cards) {
        Ok(r) => r,
        Err(e) => return vec![format!("the replay refuses the log: {e}")],
    };
    let mut failures = Vec::new();
    let departed = journal.departed();
    for (p, t) in &totals.gaps {
        if !departed.iter().any(|(d, _)| d == p) {
            failures.push(format!("no report of patient {p} for step {t}"));
        }
    }
    failures.extend(differences(
        journal,
        totals,
        &replayed.outcome,
        "replayed",
        "replay's",
    ));
    failures
}

#[cfg(test)]
mod tests {
    use super::*;
    use auctioneer::journal::Record;
    use std::collections::BTreeSet;

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<u64> = (1..=100).collect();
        assert_eq!(percentile(&v, 0.5), Some(50));
        assert_eq!(percentile(&v, 0.99), Some(99));
        assert_eq!(percentile(&[7], 0.99), Some(7));
        assert_eq!(percentile(&[], 0.5), None);
    }

    #[test]
    fn the_nemesis_cycles_through_every_kind() {
        let mut nemesis = Nemesis::new(1, Some(Duration::from_millis(100)));
        let kinds: Vec<Kind> = (0..9).map(|_| nemesis.next_kind()).collect();
        for cycle in kinds.chunks(3) {
            let set: BTreeSet<Kind> = cycle.iter().copied().collect();
            assert_eq!(set.len(), 3, "{kinds:?}");
        }
        let again: Vec<Kind> = {
            let mut n = Nemesis::new(1, Some(Duration::from_millis(100)));
            (0..9).map(|_| n.next_kind()).collect()
        };
        assert_eq!(kinds, again, "seeded");
    }

    /// A later patient's agent not yet started is never killed (nor
    /// started by a restart), nor one started whose patient has not
    /// arrived at the step under way; those that have arrived are.
    #[test]
    fn the_nemesis_kills_only_started_agents_whose_patient_has_arrived() {
        let dir = tempfile::tempdir().expect("temp dir");
        let log = dir.path().join("log.jsonl");
        let step = |t: u32| {
            Record::Allocation(auctioneer::journal::StepRecord {
                step: t,
                ..Default::default()
            })
            .to_line()
        };
        // Steps 0 and 1 logged: step 2 is under way.
        std::fs::write(&log, format!("{}\n{}\n", step(0), step(1))).expect("write");
        let ward = protocol::ward::Ward {
            run: RunId::new("t").expect("run id"),
            scenario: "s".to_string(),
            draw: 0,
            trial: 0,
            patients: 4,
            resources: 2,
            pathway_length: 2,
            horizon: 10,
            mechanism: "fcfs".to_string(),
            copies: Vec::new(),
            durations: Vec::new(),
            arrivals: vec![0, 0, 3, 5],
            priced: None,
            digest: String::new(),
        };
        let sleep = |kind, name: &str| {
            Member::new(
                kind,
                name.to_string(),
                Path::new("sleep"),
                vec!["30".into()],
                dir.path(),
            )
        };
        let mut members = vec![
            sleep(Kind::Router, "the router"),
            sleep(Kind::Auctioneer, "the auctioneer"),
        ];
        for i in 0..4 {
            members.push(sleep(Kind::Agent, &format!("agent {i}")));
        }
        // Agents 0 and 1 arrived at step 0, agent 2 (arriving at step 3)
        // is started at step 2, agent 3 (step 5) not yet.
        for m in &mut members[..FIRST_AGENT + 3] {
            m.proc.start().expect("sleep starts");
        }
        let mut ledger = Ledger {
            start: Instant::now(),
            lives: Vec::new(),
        };
        let mut tail = LogTail::new(&log);
        tail.refresh();
        let mut nemesis = Nemesis::new(7, Some(Duration::from_millis(1)));
        let mut run_faults = BTreeMap::new();
        for _ in 0..60 {
            nemesis.next_due = Instant::now();
            nemesis
                .tick(
                    &mut members,
                    &ward,
                    &mut tail,
                    &mut ledger,
                    &mut run_faults,
                    true,
                )
                .expect("tick");
            if let Some(f) = &mut nemesis.pending {
                f.restart_at = Instant::now();
            }
            nemesis
                .tick(
                    &mut members,
                    &ward,
                    &mut tail,
                    &mut ledger,
                    &mut run_faults,
                    true,
                )
                .expect("tick");
            // Recovered (the log is not growing here): the next fault.
            assert!(nemesis.pending.as_ref().is_none_or(|f| f.restarted));
            nemesis.pending = None;
        }
        let agents = run_faults.get(&Kind::Agent).copied().unwrap_or(0) as usize;
        assert!(agents >= 5, "{run_faults:?}");
        let lives: Vec<usize> = members[FIRST_AGENT..]
            .iter()
            .map(|m| m.proc.lives())
            .collect();
        assert_eq!(lives[2], 1, "agent 2 has not arrived: {lives:?}");
        assert_eq!(lives[3], 0, "agent 3 was never started: {lives:?}");
        assert_eq!(lives[0] + lives[1], 2 + agents, "{lives:?}");
    }

    #[test]
    fn memory_compares_the_first_minute_with_the_last() {
        let mut ledger = Ledger {
            start: Instant::now(),
            lives: Vec::new(),
        };
        let s = Duration::from_secs;
        ledger.lives = vec![
            (Kind::Agent, 100, s(10)),
            (Kind::Agent, 300, s(50)),
            (Kind::Agent, 1000, s(100)),
            (Kind::Agent, 220, s(170)),
            (Kind::Agent, 220, s(179)),
        ];
        let m = &ledger.memory(s(180), s(30), s(150))[&Kind::Agent];
        assert_eq!(m.first_minute_kib, Some(200.0));
        assert_eq!(m.last_minute_kib, Some(220.0));
        assert_eq!((m.first_minute_lives, m.last_minute_lives), (2, 2));
        assert!((m.growth.expect("growth") - 1.1).abs() < 1e-12);
        assert_eq!(
            ledger.memory(s(180), s(30), s(150))[&Kind::Router].growth,
            None
        );
        // A first run longer than a minute is the first window.
        let m = &ledger.memory(s(180), s(100), s(150))[&Kind::Agent];
        assert_eq!(m.first_minute_lives, 3);
    }
}

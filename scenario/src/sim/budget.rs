//! What a run will need, estimated from its scenario before anything runs,
//! so that work that cannot fit this machine is refused at once, with one
//! line naming the fields and the estimate, instead of aborting (or taking
//! the machine down) hours later.
//!
//! A run's memory is its solved policies: each patient's [`Policy`] holds
//! `3 (2K + 1)` states of `V` per step ([`Policy::bytes`]; the regret and
//! `Q` of a bid are computed from `V` when it is made, not stored);
//! everything else of a population is small. In a ward beyond the paper
//! (partial orders, uses of several steps) a patient's states are those of
//! its pathway's [`agent::model::Space`], more than the chain's: the
//! estimate draws every draw's pathways and patients (cheap beside solving
//! them) and counts each policy's tables exactly ([`Policy::bytes_in`]),
//! the largest population of the draws. A whole experiment holds one
//! population per draw under way, at most one per worker thread. A trial
//! that records its trace (`simulate`) adds one record per patient and step.
//! A launch runs one agent process per patient, each with its own policy.
//! The exact solver (`scenario optimum`) holds two steps of values over the
//! joint state of one draw.
//! The limit is [`net::MemoryLimit`]: `AUCMDP_MEMORY_LIMIT`, or the smallest
//! of the machine's available memory, the process's rlimits and its
//! cgroup's memory limit.

use crate::config::method::Method;
use crate::config::{Budget, Scenario, SweepPoint};
use crate::planners::optimum;
use crate::sim::experiment::method_trials;
use crate::sim::simulate::PatientStep;
use crate::world::population;
use crate::world::prior::ConditionProfile;
use agent::model::{Shape, Space, Twins};
use agent::{Policy, ResourceState};
use net::{FlagError, MemoryLimit};
use std::path::Path;

/// What one patient's model, state and bookkeeping take beside its policy.
pub const PATIENT_BYTES: u64 = 512;
/// What a process of this workspace takes before any patient: the
/// executable, the allocator, the runtime.
pub const PROCESS_BYTES: u64 = 16 << 20;
/// An agent process's resident memory before its policy (BENCHMARKS.md:
/// about 12 MiB with zenoh's buffers).
pub const AGENT_PROCESS_BYTES: u64 = 14 << 20;

/// One population of `point` on the paper's ward (docs/model.md §1.3):
/// every patient's policy and
/// model.
pub fn population_bytes(point: SweepPoint) -> u64 {
    let p = point.point;
    u64::from(p.patients).saturating_mul(
        Policy::bytes(p.pathway_length, point.horizon).saturating_add(PATIENT_BYTES),
    )
}

/// The policy tables of one population of a point in a scenario's ward.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Policies {
    /// Every patient's policy tables, summed, in the draw that needs the
    /// most.
    pub total: u64,
    /// The largest one patient's.
    pub largest: u64,
    /// The resource states that patient's policy is solved over (one per
    /// class of twin positions, `agent::model::Twins`).
    pub largest_states: u64,
}

/// The policies of `point` in `scenario`'s ward. On the paper's pathways
/// (docs/model.md §2.2) every
/// patient's is [`Policy::bytes`], drawn or not. Beyond them (`[ward]`
/// precedence or durations), every draw's conditions and patients are
/// drawn as `scenario run` draws them (`population::conditions_in`,
/// `population::patient`), not solved, and each patient's pathway counted
/// with [`Policy::bytes_in`] (its twin positions solved once); the estimate is the draw with the largest
/// total, to the byte. A draw that cannot be made (the run reports why)
/// counts every patient at [`Space::bound`]'s states.
pub fn policies(scenario: &Scenario, point: SweepPoint) -> Policies {
    let p = point.point;
    let n = u64::from(p.patients);
    let ward = &scenario.ward;
    if ward.precedence >= 1.0 && ward.durations.max() <= 1 {
        let one = Policy::bytes(p.pathway_length, point.horizon);
        return Policies {
            total: n.saturating_mul(one),
            largest: one,
            largest_states: ResourceState::count(p.pathway_length) as u64,
        };
    }
    let per_resource = ward.durations.of(p.resources);
    let copies_per_resource = ward.copies.of(p.resources);
    let mut out = Policies {
        total: 0,
        largest: 0,
        largest_states: 0,
    };
    for draw in 0..scenario.draws.max(1) {
        let Some(drawn) = draw_policies(scenario, point, &per_resource, &copies_per_resource, draw)
        else {
            let states = Space::bound(p.pathway_length, ward.durations.max(), false);
            let states = u64::try_from(states).unwrap_or(u64::MAX);
            let one = states
                .saturating_mul(u64::from(point.horizon) + 1)
                .saturating_mul(8 * 3);
            return Policies {
                total: n.saturating_mul(one),
                largest: one,
                largest_states: states,
            };
        };
        out.total = out.total.max(drawn.total);
        if drawn.largest > out.largest {
            out.largest = drawn.largest;
            out.largest_states = drawn.largest_states;
        }
    }
    out
}

/// One draw's policies, each pathway's counted once.
fn draw_policies(
    scenario: &Scenario,
    point: SweepPoint,
    per_resource: &[u32],
    copies_per_resource: &[u32],
    draw: u32,
) -> Option<Policies> {
    // Per patient: its policy's bytes and states.
    let sizes = per_patient(scenario, point, per_resource, draw, |c, shape| {
        let copies: Vec<u32> = c
            .pathway
            .iter()
            .map(|&r| copies_per_resource[r as usize])
            .collect();
        let twins = Twins::of(shape, &c.pathway, &copies);
        (
            Policy::bytes_in(shape, &twins, point.horizon),
            Space::of_twins(shape, &twins).len() as u64,
        )
    })?;
    let mut out = Policies {
        total: 0,
        largest: 0,
        largest_states: 0,
    };
    for (bytes, states) in sizes {
        out.total = out.total.saturating_add(bytes);
        if bytes > out.largest {
            out.largest = bytes;
            out.largest_states = states;
        }
    }
    Some(out)
}

/// One draw's conditions and patients, drawn as `scenario run` draws them
/// and not solved: per patient, `of` its condition and its pathway's shape
/// (durations by resource from `per_resource`), computed once per
/// condition. `None` when the draw cannot be made (the run reports why).
fn per_patient<T: Copy>(
    scenario: &Scenario,
    point: SweepPoint,
    per_resource: &[u32],
    draw: u32,
    of: impl Fn(&ConditionProfile, Shape) -> T,
) -> Option<Vec<T>> {
    let conditions = population::conditions_in(scenario.seed, point, &scenario.ward, draw).ok()?;
    let per_condition: Vec<T> = conditions
        .iter()
        .map(|c| {
            let durations: Vec<u32> = c
                .pathway
                .iter()
                .map(|&r| per_resource[r as usize])
                .collect();
            let shape = Shape {
                k: c.pathway.len() as u32,
                after: &c.after,
                durations: &durations,
            };
            of(c, shape)
        })
        .collect();
    (0..point.point.patients)
        .map(|i| {
            let model = population::patient(scenario.seed, point, draw, &conditions, i).ok()?;
            per_condition.get(model.condition).copied()
        })
        .collect()
}

/// One population of `point` in `scenario`'s ward: every patient's policy
/// ([`policies`]) and model. [`population_bytes`] on the paper's ward.
pub fn population_bytes_in(scenario: &Scenario, point: SweepPoint) -> u64 {
    policies(scenario, point)
        .total
        .saturating_add(u64::from(point.point.patients).saturating_mul(PATIENT_BYTES))
}

/// A recorded trace of one trial at `point`, at its longest.
pub fn trace_bytes(point: SweepPoint) -> u64 {
    u64::from(point.point.patients)
        .saturating_mul(u64::from(point.horizon))
        .saturating_mul(std::mem::size_of::<PatientStep>() as u64)
}

/// The scenario's fields as an error names them, with their values.
fn fields(file: &Path, scenario: &Scenario, point: SweepPoint) -> String {
    format!(
        "{}: fields `patients` = {}, `pathway_length` = {}, `horizon` = {} ({} steps)",
        file.display(),
        point.point.patients,
        point.point.pathway_length,
        scenario.horizon,
        point.horizon
    )
}

fn detail(point: SweepPoint, policies: Policies, copies: u64) -> String {
    let p = point.point;
    format!(
        "{copies} x {} patients x {} per policy ({} steps x {} states of 8 bytes)",
        p.patients,
        net::human(policies.largest),
        point.horizon,
        3 * policies.largest_states
    )
}

/// `scenario run`: the largest point's population, once per draw that can
/// be under way at once (`threads` workers).
pub fn check_run(file: &Path, scenario: &Scenario, threads: usize) -> Result<u64, FlagError> {
    let limit = MemoryLimit::of_this_machine()?;
    let points = scenario.points();
    let jobs = points.len() as u64 * u64::from(scenario.draws);
    let copies = (threads as u64).clamp(1, jobs.max(1));
    let Some((worst, bytes)) = points
        .iter()
        .map(|&p| (p, population_bytes_in(scenario, p)))
        .max_by_key(|&(_, bytes)| bytes)
    else {
        return Ok(PROCESS_BYTES);
    };
    let need = bytes.saturating_mul(copies).saturating_add(PROCESS_BYTES);
    let detail = detail(worst, policies(scenario, worst), copies);
    limit.check(&fields(file, scenario, worst), need, &detail)?;
    Ok(need)
}

/// Nanoseconds per cell of a policy's table (`V`) when solving
/// (BENCHMARKS.md: a K = 4, tau = 40 patient, 1107 cells, in 5 µs), and per
/// patient and step of a trial (one N = 10, tau = 100 trial in 28 µs).
const SOLVE_NS_PER_CELL: f64 = 4.5;
const TRIAL_NS_PER_PATIENT_STEP: f64 = 30.0;
/// UCT's search (BENCHMARKS.md, "UCT's search in the budget", fitted on
/// setups (a), (c) and (d) to within a factor of 2 per size): a decision
/// with a `rollouts` budget costs `rollouts * N * (BASE + PER_POSITION *
/// K)` nanoseconds, and a trial makes a decision at each of about
/// `STEPS_PER_LOAD * (N K / capacity + 2)` steps (at most `tau`): rollouts
/// and trials end once every patient is discharged, and a patient's stay
/// grows with the ward's load, the grants all patients need per grant the
/// ward can make in a step.
const UCT_NS_BASE: f64 = 800.0;
const UCT_NS_PER_POSITION: f64 = 200.0;
const UCT_STEPS_PER_LOAD: f64 = 2.5;

/// The work of one draw of `point` in `scenario run`, in seconds on one
/// core of a machine like the benchmarks': the draw's population solved,
/// every trial of every method simulated, and UCT's search
/// ([`uct_seconds`]). It is a sharded run's cost of a cell
/// (`crate::sim::shard`), so it must stay a function of the scenario alone.
pub fn cell_seconds(scenario: &Scenario, point: SweepPoint) -> f64 {
    let p = point.point;
    let policies = policies(scenario, point);
    // Per patient, the cells of the draws' largest population.
    let cells = (policies.total / u64::from(p.patients.max(1))) as f64 / 8.0;
    let solve = f64::from(p.patients) * cells * SOLVE_NS_PER_CELL;
    let trials = f64::from(scenario.trials) * scenario.mechanisms.len() as f64;
    let simulate =
        trials * f64::from(p.patients) * f64::from(point.horizon) * TRIAL_NS_PER_PATIENT_STEP;
    (solve + simulate) / 1e9 + uct_seconds(scenario, point)
}

/// UCT's search in one draw of `point`, in seconds of one core: a decision
/// at each step of each of its trials while a patient is in the ward (the
/// fitted count of steps above). With `milliseconds` a decision takes that
/// long on each of `[uct] threads` cores; with `rollouts` it is the fitted
/// cost above. Zero without `uct` among the methods.
pub fn uct_seconds(scenario: &Scenario, point: SweepPoint) -> f64 {
    if !scenario.mechanisms.contains(&Method::Uct) {
        return 0.0;
    }
    let trials = f64::from(method_trials(scenario, Method::Uct).min(scenario.trials));
    let p = point.point;
    let (n, k) = (f64::from(p.patients), f64::from(p.pathway_length));
    let ward = &scenario.ward;
    // Grants the ward can make per step: a copy held for a use of several
    // steps is free again only after it.
    let capacity: f64 = (0..p.resources as usize)
        .map(|r| f64::from(ward.copies.at(r)) / f64::from(ward.durations.at(r).max(1)))
        .sum();
    let steps =
        (UCT_STEPS_PER_LOAD * (n * k / capacity.max(1.0) + 2.0)).min(f64::from(point.horizon));
    let decision = match scenario.uct.budget {
        Budget::Millis(ms) => ms as f64 / 1e3 * f64::from(scenario.uct.threads.max(1)),
        Budget::Rollouts(rollouts) => {
            rollouts as f64 * n * (UCT_NS_BASE + UCT_NS_PER_POSITION * k) / 1e9
        }
    };
    trials * steps * decision
}

/// The work of one draw of `point` in `scenario optimum`, in the same
/// units as [`cell_seconds`] though not calibrated against a clock: the
/// exact solver's joint states, each visited once per step. Only the
/// ratios between cells matter (they balance the shards).
pub fn optimum_cell_seconds(scenario: &Scenario, point: SweepPoint) -> f64 {
    let (states, _) = optimum_need(scenario, point);
    states as f64 * f64::from(point.horizon) * SOLVE_NS_PER_CELL / 1e9
        + cell_seconds(scenario, point)
}

/// The work of `scenario run`, in seconds on `threads` cores of a machine
/// like the benchmarks': every draw's population solved, and every trial
/// of every method simulated ([`cell_seconds`] per point and draw).
pub fn run_seconds(scenario: &Scenario, threads: usize) -> f64 {
    let per_draw: f64 = scenario
        .points()
        .iter()
        .map(|point| cell_seconds(scenario, *point))
        .sum();
    per_draw * f64::from(scenario.draws) / threads.max(1) as f64
}

/// A one-line note for a run whose work is huge (over ten minutes by
/// [`run_seconds`]), naming the fields; none otherwise.
pub fn work_note(file: &Path, scenario: &Scenario, threads: usize) -> Option<String> {
    let seconds = run_seconds(scenario, threads);
    (seconds > 600.0).then(|| {
        format!(
            "note: {}: fields `patients`, `horizon` = {}, `draws` = {}, `trials` = {}, `mechanisms` ({}): about {:.1} hours of work on {threads} threads of a machine like this one (solving every draw's policies, simulating every trial and UCT's search); --threads, fewer draws or trials, or a bigger machine shorten it",
            file.display(),
            scenario.horizon,
            scenario.draws,
            scenario.trials,
            scenario.mechanisms.len(),
            seconds / 3600.0
        )
    })
}

/// One trial in this process (`simulate`, `inspect`): its population and,
/// when `trace`, its recorded trace.
pub fn check_trial(
    file: &Path,
    scenario: &Scenario,
    point: SweepPoint,
    trace: bool,
) -> Result<u64, FlagError> {
    let limit = MemoryLimit::of_this_machine()?;
    let need = population_bytes_in(scenario, point)
        .saturating_add(if trace { trace_bytes(point) } else { 0 })
        .saturating_add(PROCESS_BYTES);
    let detail = detail(point, policies(scenario, point), 1);
    limit.check(&fields(file, scenario, point), need, &detail)?;
    Ok(need)
}

/// A launch on this machine: one agent process per patient, each with its
/// policy and its card's uniforms, and the auctioneer.
pub fn check_launch(file: &Path, scenario: &Scenario, point: SweepPoint) -> Result<u64, FlagError> {
    let limit = MemoryLimit::of_this_machine()?;
    let p = point.point;
    let per_agent = policies(scenario, point)
        .largest
        .saturating_add(8 * u64::from(point.horizon))
        .saturating_add(AGENT_PROCESS_BYTES);
    let need = u64::from(p.patients)
        .saturating_mul(per_agent)
        .saturating_add(2 * PROCESS_BYTES);
    limit.check(
        &fields(file, scenario, point),
        need,
        &format!(
            "{} agent processes x {} each: its policy, its uniforms and {} of process",
            p.patients,
            net::human(per_agent),
            net::human(AGENT_PROCESS_BYTES)
        ),
    )?;
    Ok(need)
}

/// `scenario optimum` at `point`: the exact solver's values and successor
/// lists, the draw's population and the process. On the paper's ward
/// [`optimum::memory_bytes`] (every resource state counted: the solver's
/// largest case); beyond it the draw with the most joint states, each
/// patient's pathway counted with [`Space::of`] ([`optimum::ward_memory`]),
/// the draw with the most bytes, or the chain's count when a draw cannot be
/// made. Returns its joint states and the bytes.
pub fn optimum_need(scenario: &Scenario, point: SweepPoint) -> (u128, u64) {
    let p = point.point;
    let n = p.patients as usize;
    let chain = (
        optimum::joint_states(n, p.pathway_length),
        optimum::memory_bytes(n, p.pathway_length),
    );
    let (states, solver) = if scenario.ward.is_spec() {
        chain
    } else {
        let per_resource = scenario.ward.durations.of(p.resources);
        (0..scenario.draws.max(1))
            .map(|draw| draw_spaces(scenario, point, &per_resource, draw))
            .try_fold((0u128, 0u64), |worst, drawn| {
                let (spaces, ks) = drawn?;
                let (states, bytes) = optimum::ward_memory(&spaces, &ks);
                Some(if bytes > worst.1 {
                    (states, bytes)
                } else {
                    worst
                })
            })
            .unwrap_or(chain)
    };
    let bytes = solver
        .saturating_add(population_bytes_in(scenario, point))
        .saturating_add(PROCESS_BYTES);
    (states, bytes)
}

/// [`optimum_need`]'s bytes.
pub fn optimum_bytes(scenario: &Scenario, point: SweepPoint) -> u64 {
    optimum_need(scenario, point).1
}

/// One draw's resource states per patient as the exact solver counts them
/// (every state of its pathway, [`Space::of`]) and its pathway's length,
/// drawn as `scenario run` draws them and not solved; `None` when the draw
/// cannot be made (the run reports why).
pub fn draw_spaces(
    scenario: &Scenario,
    point: SweepPoint,
    per_resource: &[u32],
    draw: u32,
) -> Option<(Vec<usize>, Vec<u32>)> {
    per_patient(scenario, point, per_resource, draw, |_, shape| {
        (Space::of(shape).len(), shape.k)
    })
    .map(|v| v.into_iter().unzip())
}

/// `scenario optimum`: the point that needs the most, one draw at a time.
pub fn check_optimum(file: &Path, scenario: &Scenario) -> Result<u64, FlagError> {
    check_optimum_within(&MemoryLimit::of_this_machine()?, file, scenario)
}

fn check_optimum_within(
    limit: &MemoryLimit,
    file: &Path,
    scenario: &Scenario,
) -> Result<u64, FlagError> {
    let Some((worst, (states, need))) = scenario
        .points()
        .iter()
        .map(|&p| (p, optimum_need(scenario, p)))
        .max_by_key(|&(_, (_, bytes))| bytes)
    else {
        return Ok(PROCESS_BYTES);
    };
    let p = worst.point;
    limit.check(
        &fields(file, scenario, worst),
        need,
        &format!(
            "the exact solver at N = {}, K = {}: two steps of {} joint states x 8 bytes and the optimum's actions",
            p.patients, p.pathway_length, states
        ),
    )?;
    Ok(need)
}

/// `scenario deploy`: every card in memory and on disk, its uniforms as
/// numbers and as text (about 30 bytes each in JSON).
pub fn check_deploy(file: &Path, scenario: &Scenario, point: SweepPoint) -> Result<u64, FlagError> {
    let limit = MemoryLimit::of_this_machine()?;
    let per_card = 40 * u64::from(point.horizon) + 4 * PATIENT_BYTES;
    let need = u64::from(point.point.patients)
        .saturating_mul(per_card)
        .saturating_add(PROCESS_BYTES);
    limit.check(
        &fields(file, scenario, point),
        need,
        &format!(
            "{} cards x {} steps of health uniforms",
            point.point.patients, point.horizon
        ),
    )?;
    Ok(need)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_policy_is_v_over_every_state_and_step() {
        // K = 4: 9 resource states, 27 states; horizon 100: V has 101
        // layers (the regret and Q are computed from V when bidding).
        assert_eq!(Policy::bytes(4, 100), 8 * 27 * 101);
        let point = SweepPoint::new(3000, 4, 4, 4, 30_000);
        // A ward too large for most machines, 3,000 patients over 30,000
        // steps: about 19.4 GB of policy tables (50 GB when
        // the regret and Q of the states with a bid were stored too, 58 GB
        // when those of every state were).
        let gb = population_bytes(point) as f64 / 1e9;
        assert!((19.0..20.0).contains(&gb), "{gb}");
    }

    /// UCT's search is counted: nothing without `uct`; linear in the
    /// rollouts and in UCT's trials; a `milliseconds` budget is that long
    /// at every step on every tree's core; more load (copies taken away)
    /// means more decisions, never more than `tau`.
    #[test]
    fn uct_search_is_in_a_cells_work() {
        let base = "name = \"u\"\npatients = 6\nresources = 4\nconditions = 4\npathway_length = 4\nhorizon = 40\ndraws = 1\ntrials = 20\nseed = 1\n";
        let cell = |extra: &str| {
            let s = load(&format!("{base}{extra}"));
            let point = s.points()[0];
            (cell_seconds(&s, point), uct_seconds(&s, point))
        };
        let (auctions, none) = cell("mechanisms = [\"fcfs\"]\n");
        assert_eq!(none, 0.0);
        let with = |uct: &str| cell(&format!("mechanisms = [\"fcfs\", \"uct\"]\n[uct]\n{uct}"));
        let (total, r1000) = with("rollouts = 1000\n");
        assert!(
            r1000 > 0.0 && total > auctions + r1000 * 0.999,
            "{total} {auctions} {r1000}"
        );
        let (_, r2000) = with("rollouts = 2000\n");
        assert!((r2000 / r1000 - 2.0).abs() < 1e-9, "{r2000} {r1000}");
        let (_, five) = with("rollouts = 1000\ntrials = 5\n");
        assert!((r1000 / five - 4.0).abs() < 1e-9, "{r1000} {five}");
        // 20 trials x 20 steps (below) x 2 trees x 3 ms.
        let (_, ms) = with("milliseconds = 3\nthreads = 2\n");
        assert!((ms - 20.0 * 20.0 * 2.0 * 0.003).abs() < 1e-9, "{ms}");
        // Load 6 x 4 / 4 = 6: 2.5 (6 + 2) = 20 steps of the 40. Half the
        // capacity (each use two steps): 2.5 (12 + 2) = 35; a quarter: 40.
        let (_, long) = with("rollouts = 1000\n[ward]\ndurations = 2\n");
        assert!((long / r1000 - 35.0 / 20.0).abs() < 1e-9, "{long} {r1000}");
        let (_, capped) = with("rollouts = 1000\n[ward]\ndurations = 4\n");
        assert!(
            (capped / r1000 - 40.0 / 20.0).abs() < 1e-9,
            "{capped} {r1000}"
        );
    }

    fn load(text: &str) -> Scenario {
        let dir = tempfile::tempdir().expect("temp dir");
        let file = dir.path().join("s.toml");
        std::fs::write(&file, text).expect("write");
        Scenario::load(&file).expect("a scenario")
    }

    /// The exact solver's two steps of values at N = 5, K = 4 (219 MiB, and
    /// 16 MiB of process) do not fit in 100 MiB: refused naming N, K, the
    /// bytes and the limit; N = 2, 3, 4 (about 24 MiB at most) fit.
    #[test]
    fn the_optimum_is_refused_when_its_values_cannot_fit() {
        let limit = MemoryLimit {
            bytes: 100 << 20,
            source: "the test's limit".to_string(),
        };
        let text = |patients: &str| {
            format!("name = \"o\"\npatients = {patients}\nresources = 4\nconditions = 4\npathway_length = 4\nhorizon = \"10N\"\ndraws = 1\ntrials = 1\nmechanisms = [\"fcfs\"]\nseed = 1\n")
        };
        let small = check_optimum_within(&limit, Path::new("o.toml"), &load(&text("[2, 3, 4]")))
            .expect("fits");
        assert!((10 << 20..30 << 20).contains(&small), "{small}");
        let err = check_optimum_within(&limit, Path::new("o.toml"), &load(&text("[3, 5]")))
            .expect_err("does not fit")
            .to_string();
        for needed in [
            "o.toml: fields `patients` = 5, `pathway_length` = 4",
            "needs about 242.7 MiB of memory",
            "N = 5, K = 4: two steps of 14348907 joint states",
            "more than the 100.0 MiB of the test's limit",
        ] {
            assert!(err.contains(needed), "{needed}: {err}");
        }
    }

    /// A ward beyond the paper: partial orders and uses of several steps
    /// give more states than the chain's `2K + 1`. The estimate is the
    /// tables of the policies a run solves, to the byte, in the draw that
    /// needs the most; the chain's formula fell short of them.
    #[test]
    fn a_partial_order_wards_estimate_is_its_solved_policies() {
        let scenario = load("name = \"w\"\npatients = [3, 6]\nresources = 5\nconditions = 3\npathway_length = 4\nhorizon = 12\ndraws = 3\ntrials = 1\nmechanisms = [\"fcfs\"]\nseed = 7\n[ward]\nprecedence = 0.3\ndurations = [2, 1, 3, 1, 1]\n");
        for point in scenario.points() {
            let populations: Vec<_> = (0..scenario.draws)
                .map(|draw| {
                    crate::world::population::Population::draw_in(
                        scenario.seed,
                        point,
                        &scenario.ward,
                        draw,
                    )
                    .expect("a population")
                })
                .collect();
            let solved = |pop: &crate::world::population::Population| -> u64 {
                pop.policies.iter().map(Policy::table_bytes).sum()
            };
            let total = populations.iter().map(solved).max().expect("draws");
            let largest = populations
                .iter()
                .flat_map(|pop| pop.policies.iter().map(Policy::table_bytes))
                .max()
                .expect("patients");
            let estimate = policies(&scenario, point);
            assert_eq!(estimate.total, total, "{point:?}");
            assert_eq!(estimate.largest, largest, "{point:?}");
            let n = u64::from(point.point.patients);
            assert_eq!(
                population_bytes_in(&scenario, point),
                total + n * PATIENT_BYTES
            );
            assert!(
                total > n * Policy::bytes(4, point.horizon),
                "more than the chain's: {total}"
            );
        }
    }

    /// On the paper's ward (docs/model.md §1.3) the estimate is the chain's
    /// formula, without a draw.
    #[test]
    fn specs_ward_is_estimated_by_the_chain() {
        let scenario = load("name = \"s\"\npatients = [10, 20]\nresources = 4\nconditions = 4\npathway_length = 4\nhorizon = 100\ndraws = 1000000\ntrials = 1\nmechanisms = [\"fcfs\"]\nseed = 1\n");
        for point in scenario.points() {
            assert_eq!(
                population_bytes_in(&scenario, point),
                population_bytes(point)
            );
        }
    }

    #[test]
    fn the_work_of_a_run_is_estimated_from_its_fields() {
        let small = load("name = \"s\"\npatients = 10\nresources = 4\nconditions = 4\npathway_length = 4\nhorizon = 100\ndraws = 1\ntrials = 1\nmechanisms = [\"fcfs\"]\nseed = 1\n");
        // One trial of ten patients over 100 steps (30 µs) and their
        // policies (10 x 2,727 cells x 4.5 ns = 123 µs).
        let s = run_seconds(&small, 1);
        assert!((1.2e-4..1.8e-4).contains(&s), "{s}");
        assert!(work_note(Path::new("s.toml"), &small, 1).is_none());
        let huge = load("name = \"h\"\npatients = 1000\nresources = 4\nconditions = 4\npathway_length = 4\nhorizon = \"10N\"\ndraws = 10\ntrials = 1000\nmechanisms = [\"fcfs\", \"regret-iterative\"]\nseed = 1\n");
        // 10 draws x 2000 trials x 1000 patients x 10000 steps x 30 ns =
        // 6000 s, plus the policies (12 s): about 1.7 hours on one thread.
        let hours = run_seconds(&huge, 1) / 3600.0;
        assert!((1.6..1.8).contains(&hours), "{hours}");
        let note = work_note(Path::new("h.toml"), &huge, 2).expect("a note");
        assert!(
            note.contains("`draws` = 10") && note.contains("hours of work on 2 threads"),
            "{note}"
        );
    }
}

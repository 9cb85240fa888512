//! What a run will need, estimated from its scenario before anything runs,
//! so that work that cannot fit this machine is refused at once, with one
//! line naming the fields and the estimate, instead of aborting (or taking
//! the machine down) hours later.
//!
//! A run's memory is its solved policies: each patient's [`Policy`] holds
//! `3 (2K + 1)` states of `V` per step, and the regret and `Q` of the
//! `3 (2K - 1)` with a resource to bid on ([`Policy::bytes`]);
//! everything else of a population is small. A whole experiment holds one
//! population per draw under way, at most one per worker thread. A trial
//! that records its trace (`simulate`) adds one record per patient and step.
//! A launch runs one agent process per patient, each with its own policy.
//! The exact solver (`scenario optimum`) holds two steps of values over the
//! joint state of one draw.
//! The limit is [`net::MemoryLimit`]: `AUCMDP_MEMORY_LIMIT`, or what the
//! machine has available.

use crate::config::{Scenario, SweepPoint};
use crate::optimum;
use crate::simulate::PatientStep;
use agent::Policy;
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

/// One population of `point`: every patient's policy and model.
pub fn population_bytes(point: SweepPoint) -> u64 {
    let p = point.point;
    u64::from(p.patients).saturating_mul(
        Policy::bytes(p.pathway_length, point.horizon).saturating_add(PATIENT_BYTES),
    )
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

fn detail(point: SweepPoint, copies: u64) -> String {
    let p = point.point;
    format!(
        "{copies} x {} patients x {} per policy ({} steps x {} states x 3 tables of 8 bytes)",
        p.patients,
        net::human(Policy::bytes(p.pathway_length, point.horizon)),
        point.horizon,
        3 * (2 * p.pathway_length + 1)
    )
}

/// `scenario run`: the largest point's population, once per draw that can
/// be under way at once (`threads` workers).
pub fn check_run(file: &Path, scenario: &Scenario, threads: usize) -> Result<u64, FlagError> {
    let limit = MemoryLimit::of_this_machine()?;
    let points = scenario.points();
    let jobs = points.len() as u64 * u64::from(scenario.draws);
    let copies = (threads as u64).clamp(1, jobs.max(1));
    let Some(&worst) = points.iter().max_by_key(|p| population_bytes(**p)) else {
        return Ok(PROCESS_BYTES);
    };
    let need = population_bytes(worst)
        .saturating_mul(copies)
        .saturating_add(PROCESS_BYTES);
    limit.check(&fields(file, scenario, worst), need, &detail(worst, copies))?;
    Ok(need)
}

/// Nanoseconds per cell of a policy's tables when solving (BENCHMARKS.md:
/// a K = 4, tau = 40 patient, 3267 cells, in 10 µs), and per patient and
/// step of a trial (one N = 10, tau = 100 trial in 28 µs).
const SOLVE_NS_PER_CELL: f64 = 3.0;
const TRIAL_NS_PER_PATIENT_STEP: f64 = 30.0;

/// The work of `scenario run`, in seconds on `threads` cores of a machine
/// like the benchmarks': every draw's population solved, and every trial
/// of every method simulated. (UCT is budgeted by its own rollouts, not
/// counted here.)
pub fn run_seconds(scenario: &Scenario, threads: usize) -> f64 {
    let per_draw: f64 = scenario
        .points()
        .iter()
        .map(|point| {
            let p = point.point;
            let cells = Policy::bytes(p.pathway_length, point.horizon) as f64 / 8.0;
            let solve = f64::from(p.patients) * cells * SOLVE_NS_PER_CELL;
            let trials = f64::from(scenario.trials) * scenario.mechanisms.len() as f64;
            let simulate = trials
                * f64::from(p.patients)
                * f64::from(point.horizon)
                * TRIAL_NS_PER_PATIENT_STEP;
            solve + simulate
        })
        .sum();
    per_draw * f64::from(scenario.draws) / 1e9 / threads.max(1) as f64
}

/// A one-line note for a run whose work is huge (over ten minutes by
/// [`run_seconds`]), naming the fields; none otherwise.
pub fn work_note(file: &Path, scenario: &Scenario, threads: usize) -> Option<String> {
    let seconds = run_seconds(scenario, threads);
    (seconds > 600.0).then(|| {
        format!(
            "note: {}: fields `patients`, `horizon` = {}, `draws` = {}, `trials` = {}, `mechanisms` ({}): about {:.1} hours of work on {threads} threads of a machine like this one (solving every draw's policies and simulating every trial); --threads, fewer draws or trials, or a bigger machine shorten it",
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
    let need = population_bytes(point)
        .saturating_add(if trace { trace_bytes(point) } else { 0 })
        .saturating_add(PROCESS_BYTES);
    limit.check(&fields(file, scenario, point), need, &detail(point, 1))?;
    Ok(need)
}

/// A launch on this machine: one agent process per patient, each with its
/// policy and its card's uniforms, and the auctioneer.
pub fn check_launch(file: &Path, scenario: &Scenario, point: SweepPoint) -> Result<u64, FlagError> {
    let limit = MemoryLimit::of_this_machine()?;
    let p = point.point;
    let per_agent = Policy::bytes(p.pathway_length, point.horizon)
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
/// lists ([`optimum::memory_bytes`], every resource state counted: the
/// solver's largest case), the draw's population and the process.
pub fn optimum_bytes(point: SweepPoint) -> u64 {
    let p = point.point;
    optimum::memory_bytes(p.patients as usize, p.pathway_length)
        .saturating_add(population_bytes(point))
        .saturating_add(PROCESS_BYTES)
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
    let Some(&worst) = scenario.points().iter().max_by_key(|p| optimum_bytes(**p)) else {
        return Ok(PROCESS_BYTES);
    };
    let p = worst.point;
    let need = optimum_bytes(worst);
    limit.check(
        &fields(file, scenario, worst),
        need,
        &format!(
            "the exact solver at N = {}, K = {}: two steps of {} joint states x 8 bytes and the optimum's actions",
            p.patients,
            p.pathway_length,
            optimum::joint_states(p.patients as usize, p.pathway_length)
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
    fn a_policy_is_three_tables_of_every_state_and_step() {
        // K = 4: 9 resource states, 27 states; horizon 100: V has 101
        // layers; the regret and Q 100 each, over the 7 states with an
        // eligible resource (21 with health).
        assert_eq!(Policy::bytes(4, 100), 8 * (27 * 101 + 2 * 21 * 100));
        let point = SweepPoint::new(3000, 4, 4, 4, 30_000);
        // The example: about 50 GB of policy tables (58 GB before
        // the regret and Q tables kept only the states with a bid).
        let gb = population_bytes(point) as f64 / 1e9;
        assert!((49.0..51.0).contains(&gb), "{gb}");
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

    #[test]
    fn the_work_of_a_run_is_estimated_from_its_fields() {
        let small = load("name = \"s\"\npatients = 10\nresources = 4\nconditions = 4\npathway_length = 4\nhorizon = 100\ndraws = 1\ntrials = 1\nmechanisms = [\"fcfs\"]\nseed = 1\n");
        // One trial of ten patients over 100 steps (30 µs) and their
        // policies (10 x 8,127 cells x 3 ns = 244 µs).
        let s = run_seconds(&small, 1);
        assert!((2.0e-4..4.0e-4).contains(&s), "{s}");
        assert!(work_note(Path::new("s.toml"), &small, 1).is_none());
        let huge = load("name = \"h\"\npatients = 1000\nresources = 4\nconditions = 4\npathway_length = 4\nhorizon = \"10N\"\ndraws = 10\ntrials = 1000\nmechanisms = [\"fcfs\", \"regret-iterative\"]\nseed = 1\n");
        // 10 draws x 2000 trials x 1000 patients x 10000 steps x 30 ns =
        // 6000 s, plus the policies (23 s): about 1.7 hours on one thread.
        let hours = run_seconds(&huge, 1) / 3600.0;
        assert!((1.6..1.8).contains(&hours), "{hours}");
        let note = work_note(Path::new("h.toml"), &huge, 2).expect("a note");
        assert!(
            note.contains("`draws` = 10") && note.contains("hours of work on 2 threads"),
            "{note}"
        );
    }
}

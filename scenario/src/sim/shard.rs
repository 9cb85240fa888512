//! Sweeps beyond one machine: which cells (a point and a draw) the K-th of
//! N shards runs. The shares are disjoint, cover every cell and take about
//! equal time by the budget's estimate of a cell's work
//! ([`crate::sim::budget::cell_seconds`]); the assignment is a function of
//! the scenario and N alone, so every shard, and the merge that checks
//! them, computes the same one without talking to the others.

use crate::config::Scenario;
use crate::sim::budget;
use crate::sim::experiment::{self, Cell};
use serde::{Deserialize, Serialize};
use std::fmt;

/// The K-th (from 0) of N shares of a sweep's cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub k: u32,
    pub n: u32,
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

impl Shard {
    /// A shard from its coordinates, checked: `0 <= k < n`.
    pub fn new(k: u32, n: u32) -> Result<Shard, String> {
        if n == 0 {
            return Err("the number of shards N must be at least 1".to_string());
        }
        if k >= n {
            return Err(format!(
                "shard {k} of {n}: K counts from 0, so it must be below N = {n}"
            ));
        }
        Ok(Shard { k, n })
    }

    /// `K/N`, as `--shard` takes it.
    pub fn parse(text: &str) -> Result<Shard, String> {
        let bad =
            || format!("expected K/N (K from 0 to N - 1), or slurm, or k8s; found \"{text}\"");
        let (k, n) = text.split_once('/').ok_or_else(bad)?;
        let k: u32 = k.trim().parse().map_err(|_| bad())?;
        let n: u32 = n.trim().parse().map_err(|_| bad())?;
        Shard::new(k, n)
    }

    /// A Slurm job array's task: K is `SLURM_ARRAY_TASK_ID` less
    /// `SLURM_ARRAY_TASK_MIN` (an array need not start at 0), divided by
    /// `SLURM_ARRAY_TASK_STEP` when there is one; N is
    /// `SLURM_ARRAY_TASK_COUNT`. `env` looks a variable up.
    pub fn from_slurm(env: impl Fn(&str) -> Option<String>) -> Result<Shard, String> {
        let id = number(&env, "SLURM_ARRAY_TASK_ID", true)?;
        let count = number(&env, "SLURM_ARRAY_TASK_COUNT", true)?;
        let min = number(&env, "SLURM_ARRAY_TASK_MIN", false)?.unwrap_or(0);
        let step = number(&env, "SLURM_ARRAY_TASK_STEP", false)?.unwrap_or(1);
        let (id, count) = (id.unwrap_or(0), count.unwrap_or(0));
        if step == 0 {
            return Err("SLURM_ARRAY_TASK_STEP=0: expected at least 1".to_string());
        }
        if id < min || (id - min) % step != 0 {
            return Err(format!(
                "SLURM_ARRAY_TASK_ID={id} is not in the array from SLURM_ARRAY_TASK_MIN={min} by steps of {step}"
            ));
        }
        let k = (id - min) / step;
        Shard::new(k, count).map_err(|e| {
            format!("SLURM_ARRAY_TASK_ID={id} (SLURM_ARRAY_TASK_MIN={min}) and SLURM_ARRAY_TASK_COUNT={count}: {e}; the array must be one range, such as --array=0-{}", count.max(1) - 1)
        })
    }

    /// A Kubernetes Indexed Job's pod: K is `JOB_COMPLETION_INDEX`, N the
    /// job's completions, given as `--shards N`.
    pub fn from_k8s(env: impl Fn(&str) -> Option<String>, n: u32) -> Result<Shard, String> {
        let k = number(&env, "JOB_COMPLETION_INDEX", true)?.unwrap_or(0);
        Shard::new(k, n).map_err(|e| format!("JOB_COMPLETION_INDEX={k} with --shards {n}: {e}"))
    }
}

/// A variable's value as a number; `None` when it is unset and not
/// `required`.
fn number(
    env: &impl Fn(&str) -> Option<String>,
    name: &str,
    required: bool,
) -> Result<Option<u32>, String> {
    match env(name) {
        None if required => Err(format!("{name} is not set")),
        None => Ok(None),
        Some(v) => v
            .trim()
            .parse()
            .map(Some)
            .map_err(|_| format!("{name}=\"{v}\": expected a whole number")),
    }
}

/// The shard (from 0 to `n - 1`) of each cell of cost `costs[i]`: the
/// longest first, each to the shard with the least work so far (the lowest
/// on a tie), so that no shard holds more than the others by more than one
/// cell's work. Deterministic: ties between cells go by their index.
pub fn assign(costs: &[f64], n: u32) -> Vec<u32> {
    let mut order: Vec<usize> = (0..costs.len()).collect();
    order.sort_by(|&a, &b| costs[b].total_cmp(&costs[a]).then(a.cmp(&b)));
    let mut load = vec![0.0f64; n.max(1) as usize];
    let mut out = vec![0; costs.len()];
    for i in order {
        let (least, _) = load
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1).then(a.0.cmp(&b.0)))
            .expect("at least one shard");
        load[least] += costs[i].max(0.0);
        out[i] = least as u32;
    }
    out
}

/// What a sharded command runs per cell, for its cost.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Command {
    Run,
    Optimum,
    Bound,
}

impl Command {
    pub fn name(self) -> &'static str {
        match self {
            Command::Run => "run",
            Command::Optimum => "optimum",
            Command::Bound => "bound",
        }
    }
}

/// Every cell `command` runs, in order: for `run` every point and draw
/// ([`experiment::cells`]); for `optimum` and `bound` every size and draw,
/// a size being a point of the first belief mode (a cell runs every mode
/// of its size, which share the draw's population and the optimum or the
/// bound).
pub fn all_cells(scenario: &Scenario, command: Command) -> Vec<Cell> {
    match command {
        Command::Run => experiment::cells(scenario),
        Command::Optimum | Command::Bound => size_cells(scenario),
    }
}

/// Every size and draw, by size, then draw.
pub fn size_cells(scenario: &Scenario) -> Vec<Cell> {
    let first = scenario.beliefs[0];
    scenario
        .points()
        .iter()
        .enumerate()
        .filter(|(_, p)| p.beliefs == first)
        .flat_map(|(point, _)| (0..scenario.draws).map(move |draw| Cell { point, draw }))
        .collect()
}

/// The estimated work of each of `cells`, in seconds of one core.
pub fn costs(scenario: &Scenario, command: Command, cells: &[Cell]) -> Vec<f64> {
    let points = scenario.points();
    // A point's cost is the same in every draw: estimated once.
    let mut per_point: Vec<Option<f64>> = vec![None; points.len()];
    cells
        .iter()
        .map(|c| {
            *per_point[c.point].get_or_insert_with(|| {
                let point = points[c.point];
                match command {
                    Command::Run => budget::cell_seconds(scenario, point),
                    Command::Optimum => budget::optimum_cell_seconds(scenario, point),
                    // Every belief mode's trials of the size.
                    Command::Bound => {
                        budget::cell_seconds(scenario, point) * scenario.beliefs.len() as f64
                    }
                }
            })
        })
        .collect()
}

/// The cells of `shard`, in the order of [`all_cells`], with their
/// estimated seconds.
pub fn cells_of(scenario: &Scenario, command: Command, shard: Shard) -> Vec<(Cell, f64)> {
    let cells = all_cells(scenario, command);
    let costs = costs(scenario, command, &cells);
    let owner = assign(&costs, shard.n);
    cells
        .into_iter()
        .zip(costs)
        .zip(owner)
        .filter(|&(_, o)| o == shard.k)
        .map(|(c, _)| c)
        .collect()
}

/// A row of `scenario optimum` or `scenario bound` with its place: its
/// cell and the index of its belief mode among the scenario's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Tagged<R> {
    pub cell: Cell,
    pub mode: usize,
    pub row: R,
}

/// The rows in the order the reports read them: by size, then belief mode,
/// then draw. The whole run and the merge of its shards both order their
/// rows with this.
pub fn in_report_order<R>(mut rows: Vec<Tagged<R>>) -> Vec<R> {
    rows.sort_by_key(|t| (t.cell.point, t.mode, t.cell.draw));
    rows.into_iter().map(|t| t.row).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::collections::HashMap;

    #[test]
    fn k_over_n_is_parsed_and_checked() {
        assert_eq!(Shard::parse("2/7"), Ok(Shard { k: 2, n: 7 }));
        for bad in ["7/7", "1/0", "x/2", "3", "-1/2"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }

    fn env(vars: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let map: HashMap<String, String> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |name| map.get(name).cloned()
    }

    #[test]
    fn a_slurm_array_gives_k_from_its_minimum() {
        let at = |id: &str, min: &str| {
            Shard::from_slurm(env(&[
                ("SLURM_ARRAY_TASK_ID", id),
                ("SLURM_ARRAY_TASK_MIN", min),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
            ]))
        };
        assert_eq!(at("0", "0"), Ok(Shard { k: 0, n: 4 }));
        assert_eq!(at("4", "1"), Ok(Shard { k: 3, n: 4 }));
        assert!(at("5", "1").is_err());
        let missing =
            Shard::from_slurm(env(&[("SLURM_ARRAY_TASK_COUNT", "4")])).expect_err("no task id");
        assert_eq!(missing, "SLURM_ARRAY_TASK_ID is not set");
        let bad = Shard::from_slurm(env(&[
            ("SLURM_ARRAY_TASK_ID", "x"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ]))
        .expect_err("not a number");
        assert!(bad.contains("SLURM_ARRAY_TASK_ID=\"x\""), "{bad}");
        let stepped = Shard::from_slurm(env(&[
            ("SLURM_ARRAY_TASK_ID", "6"),
            ("SLURM_ARRAY_TASK_MIN", "2"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ]));
        assert_eq!(stepped, Ok(Shard { k: 2, n: 3 }));
    }

    #[test]
    fn a_k8s_index_is_k() {
        let e = env(&[("JOB_COMPLETION_INDEX", "3")]);
        assert_eq!(Shard::from_k8s(&e, 4), Ok(Shard { k: 3, n: 4 }));
        assert!(Shard::from_k8s(&e, 3)
            .expect_err("out of range")
            .contains("JOB_COMPLETION_INDEX=3"));
        assert_eq!(
            Shard::from_k8s(env(&[]), 3),
            Err("JOB_COMPLETION_INDEX is not set".to_string())
        );
    }

    proptest! {
        /// Every cell goes to exactly one shard, and no shard's work
        /// exceeds the average by more than the largest cell's.
        #[test]
        fn shards_are_disjoint_cover_every_cell_and_balance(
            costs in proptest::collection::vec(0.0f64..100.0, 0..60),
            n in 1u32..12,
        ) {
            let owner = assign(&costs, n);
            prop_assert_eq!(owner.len(), costs.len());
            let mut load = vec![0.0; n as usize];
            for (c, &o) in costs.iter().zip(&owner) {
                prop_assert!(o < n);
                load[o as usize] += c;
            }
            let total: f64 = costs.iter().sum();
            let largest = costs.iter().copied().fold(0.0, f64::max);
            for l in &load {
                prop_assert!(*l <= total / f64::from(n) + largest + 1e-9);
            }
            prop_assert_eq!(assign(&costs, n), owner);
        }
    }

    /// On a real scenario, the shards' cells are disjoint and together
    /// every cell, for each command and several N.
    #[test]
    fn a_scenarios_shards_partition_its_cells() {
        let s = crate::sim::simulate::tests::scenario(vec![2, 5, 8], 3, 7);
        for command in [Command::Run, Command::Optimum, Command::Bound] {
            let all = all_cells(&s, command);
            for n in [1, 2, 3, 7, 40] {
                let mut seen: Vec<Cell> = (0..n)
                    .flat_map(|k| cells_of(&s, command, Shard { k, n }))
                    .map(|(c, _)| c)
                    .collect();
                seen.sort();
                let mut expected = all.clone();
                expected.sort();
                assert_eq!(seen, expected, "{command:?} N = {n}");
            }
        }
    }
}

//! Output documents: the JSON, CSV and tables the command line prints. Their
//! shapes are contracts that other tools read; see docs/cli.md.

use crate::config::method::Method;
use crate::sim::experiment::ResultRow;
use crate::sim::simulate::TrialOutcome;
use crate::world::population::Population;
use agent::model::{Category, ObtentionCase, ResourceState};
use protocol::Health;
use serde::{Deserialize, Serialize};
use serde_json::{json, Map, Value};
use std::fmt::Write as _;

/// `scenario run --json`.
pub fn results_json(name: &str, rows: &[ResultRow]) -> Value {
    json!({ "scenario": name, "results": rows })
}

/// `scenario run --out DIR`: the same rows as CSV. The paired columns
/// (`against` to `diff_trials`) come last, so that readers of the older
/// columns keep working; after them `beliefs`, and `rate` (the Poisson
/// arrival rate) only when the rows have one.
pub fn results_csv(rows: &[ResultRow]) -> String {
    let rated = rows.iter().any(|r| r.rate.is_some());
    let mut out = String::from(
        "patients,resources,pathway_length,horizon,mechanism,mean,std,draws,trials,seconds,decisions,step_seconds,against,diff,diff_low,diff_high,diff_trials,beliefs",
    );
    out.push_str(if rated { ",rate\n" } else { "\n" });
    for r in rows {
        let _ = write!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.patients,
            r.resources,
            r.pathway_length,
            r.horizon,
            r.mechanism,
            r.mean,
            r.std,
            r.draws,
            r.trials,
            r.seconds,
            r.decisions,
            r.step_seconds,
            r.against,
            r.diff,
            r.diff_low,
            r.diff_high,
            r.diff_trials,
            r.beliefs
        );
        if rated {
            let _ = write!(out, ",{}", show_rate(r.rate));
        }
        out.push('\n');
    }
    out
}

/// A Poisson rate as a table or a CSV shows it (`0.25`, `2`); empty for
/// none.
pub fn show_rate(rate: Option<f64>) -> String {
    rate.map(|r| r.to_string()).unwrap_or_default()
}

/// `scenario run`: one line per sweep point, one column per method, each
/// cell `mean ± std (seconds)`; then the same lines with each method's
/// paired difference from the reference and its 95% interval, marked `*`
/// where the interval excludes 0.
pub fn results_table(name: &str, methods: &[Method], rows: &[ResultRow]) -> String {
    let mut out = String::new();
    let Some(first) = rows.first() else {
        return out;
    };
    let _ = writeln!(
        out,
        "{name}: average reward per patient, mean ± std over {} draws of {} trials (compute seconds)",
        first.draws, first.trials
    );
    block(&mut out, methods, rows, 26, |r| {
        format!("{:.3} ± {:.3} ({:.2}s)", r.mean, r.std, r.seconds)
    });
    out.push('\n');
    let _ = writeln!(
        out,
        "paired difference from {}, per draw over the trials both ran, with its 95% bootstrap interval over draws and their trials ({} resamples); * where the interval excludes 0",
        first.against,
        crate::sim::paired::RESAMPLES
    );
    block(&mut out, methods, rows, 32, paired_cell);
    out
}

/// One block of `scenario run`'s table: a header, then a line per sweep
/// point (its Poisson rate when the rows have one, its sizes and belief
/// mode) with `cell(row)` per method, each `width` wide.
fn block(
    out: &mut String,
    methods: &[Method],
    rows: &[ResultRow],
    width: usize,
    cell: impl Fn(&ResultRow) -> String,
) {
    let rated = rows.iter().any(|r| r.rate.is_some());
    if rated {
        let _ = write!(out, "{:>6} ", "rate");
    }
    let _ = write!(
        out,
        "{:>4} {:>3} {:>3} {:>5} {:>10}",
        "N", "M", "K", "tau", "beliefs"
    );
    for m in methods {
        let _ = write!(out, " {:>width$}", m.name());
    }
    out.push('\n');
    for chunk in rows.chunks(methods.len()) {
        let r0 = &chunk[0];
        if rated {
            let _ = write!(out, "{:>6} ", show_rate(r0.rate));
        }
        let _ = write!(
            out,
            "{:>4} {:>3} {:>3} {:>5} {:>10}",
            r0.patients, r0.resources, r0.pathway_length, r0.horizon, r0.beliefs
        );
        for r in chunk {
            let _ = write!(out, " {:>width$}", cell(r));
        }
        out.push('\n');
    }
}

/// A cell of the paired block: `reference` in the reference's own column,
/// else `diff [low, high]`, with ` *` when the interval excludes 0 and
/// ` ` otherwise, so that the columns stay aligned.
fn paired_cell(r: &ResultRow) -> String {
    if r.mechanism == r.against {
        return "reference  ".to_string();
    }
    let excludes_zero = r.diff_low > 0.0 || r.diff_high < 0.0;
    format!(
        "{:+.3} [{:+.3}, {:+.3}] {}",
        r.diff,
        r.diff_low,
        r.diff_high,
        if excludes_zero { '*' } else { ' ' }
    )
}

/// `scenario simulate --json`.
pub fn simulate_json(
    patients: u32,
    method: Method,
    draw: u32,
    trial: u32,
    outcome: &TrialOutcome,
) -> Value {
    let allocations: Vec<Value> = outcome
        .allocations
        .iter()
        .map(|(t, g)| json!([t, g.patient, g.resource]))
        .collect();
    json!({
        "patients": patients,
        "mechanism": method.name(),
        "draw": draw,
        "trial": trial,
        "rewards": outcome.rewards,
        "allocations": allocations,
    })
}

/// `scenario simulate` and `scenario replay` without `--json`: the
/// average, each patient's total and each grant, one per line.
pub fn trial_text(
    patients: u32,
    method: Method,
    draw: u32,
    trial: u32,
    outcome: &TrialOutcome,
) -> String {
    let mut out = format!(
        "{method}: N = {patients}, draw {draw}, trial {trial}: average reward per patient {:.3}\n",
        outcome.average_reward()
    );
    for (i, r) in outcome.rewards.iter().enumerate() {
        out.push_str(&format!("  patient {i}: total reward {r}\n"));
    }
    for (t, g) in &outcome.allocations {
        out.push_str(&format!(
            "  step {t}: resource {} to patient {}\n",
            g.resource, g.patient
        ));
    }
    out
}

/// [`inspect_doc`] with, for a named condition (`[[ward.condition]]`), its
/// name as `condition`.
pub fn inspect_json(population: &Population, index: usize) -> Value {
    let mut doc = inspect_doc(population, index);
    let condition = population.patients[index].condition;
    if let (Some(named), Value::Object(map)) = (population.ward.conditions.get(condition), &mut doc)
    {
        map.insert("condition".to_string(), json!(named.name));
    }
    doc
}

/// `scenario inspect --json`: one patient's drawn model and solved MDP.
///
/// `states` lists, for every `t` in `0..tau`, every health level and every
/// resource state reachable at `t`, with `value` the expected future
/// reward (0 in the discharge state, where the patient earns nothing), and
/// `regret` and `bid_value` (`Q`) null where nothing is eligible.
fn inspect_doc(population: &Population, index: usize) -> Value {
    let model = &population.patients[index];
    let policy = &population.policies[index];
    let k = model.k();
    let mut health_model = Map::new();
    for c in Category::ALL {
        health_model.insert(c.name().to_string(), json!(model.health.weights[c.index()]));
    }
    let mut obtention = Map::new();
    for h in Health::ALL {
        obtention.insert(
            h.name().to_string(),
            json!({
                "first": model.obtention.p(h, ObtentionCase::First),
                "next": model.obtention.p(h, ObtentionCase::Next),
            }),
        );
    }
    if !model.is_spec() || population.arrivals[index] != 0 {
        return inspect_general_json(population, index, health_model, obtention);
    }
    let mut states = Vec::new();
    for t in 0..population.horizon() {
        for h in Health::ALL {
            for s in ResourceState::all(k).filter(|s| s.reachable_at(t, k)) {
                let discharged = agent::model::is_discharge(h, s, k);
                let (regret, bid_value) = if discharged {
                    (None, None)
                } else {
                    (policy.regret(t, h, s), policy.q(t, h, s))
                };
                states.push(json!({
                    "t": t,
                    "health": h.name(),
                    "had": s.chain_parts().0,
                    "have": u8::from(s.chain_parts().1),
                    "value": policy.earnings(t, h, s),
                    "regret": regret,
                    "bid_value": bid_value,
                }));
            }
        }
    }
    json!({
        "horizon": population.horizon(),
        "pathway": model.pathway,
        "criticality": model.criticality,
        "health_model": health_model,
        "obtention": obtention,
        "states": states,
    })
}

/// [`inspect_json`] of a patient beyond the paper's model (docs/model.md
/// §10): its arrival, its
/// pathway's order, copies and durations, and per state (`t` its own time)
/// the `Had` positions, the held one with its steps left, and one entry per
/// eligible resource in `bids`.
fn inspect_general_json(
    population: &Population,
    index: usize,
    health_model: Map<String, Value>,
    obtention: Map<String, Value>,
) -> Value {
    let model = &population.patients[index];
    let policy = &population.policies[index];
    let k = model.k();
    let shape = model.shape();
    // Every state, not only those the policy solved (one per class of
    // twins): the policy answers for each.
    let space = agent::model::Space::of(shape);
    let mut states = Vec::new();
    for t in 0..population.horizon() {
        for h in Health::ALL {
            for &s in space.states() {
                if s.earliest(shape) > t {
                    continue;
                }
                let discharged = agent::model::is_discharge(h, s, k);
                let bids: Vec<Value> = if discharged {
                    Vec::new()
                } else {
                    let regrets: Vec<_> = policy.bids(protocol::BidKind::Regret, t, h, s).collect();
                    regrets
                        .iter()
                        .map(|&(r, regret)| json!({"resource": r, "regret": regret}))
                        .collect()
                };
                states.push(json!({
                    "t": t,
                    "health": h.name(),
                    "had": agent::model::positions(s.had).collect::<Vec<_>>(),
                    "have": s.have.map(|hold| json!({"position": hold.position, "left": hold.left})),
                    "value": policy.earnings(t, h, s),
                    "bids": bids,
                }));
            }
        }
    }
    json!({
        "horizon": population.horizon(),
        "arrival": population.arrivals[index],
        "pathway": model.pathway,
        "after": (0..k).map(|j| agent::model::positions(shape.before(j)).collect::<Vec<_>>()).collect::<Vec<_>>(),
        "durations": (0..k).map(|j| shape.duration(j)).collect::<Vec<_>>(),
        "copies": (0..k).map(|j| model.copies(j)).collect::<Vec<_>>(),
        "criticality": model.criticality,
        "health_model": health_model,
        "obtention": obtention,
        "states": states,
    })
}

/// One size and draw of `scenario optimum`: the exact optimum and each
/// mechanism's exact value (by name).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OptimumRow {
    pub patients: u32,
    /// The Poisson arrival rate (`[arrivals] rate`), if any.
    pub rate: Option<f64>,
    /// The belief mode the mechanisms' agents planned with.
    pub beliefs: String,
    pub draw: u32,
    pub optimal: f64,
    /// Each mechanism's value: exact, unless `errors` names it.
    pub values: Map<String, Value>,
    /// Mechanisms whose value is a Monte Carlo mean (a mode with no exact
    /// value): `{"error": standard error, "trials": n}`.
    pub errors: Map<String, Value>,
}

impl OptimumRow {
    /// A mechanism's value in this row (NaN when it has none).
    fn value(&self, mechanism: &str) -> f64 {
        self.values[mechanism].as_f64().unwrap_or(f64::NAN)
    }
}

/// The mean of `f` over a size's rows (one per draw).
fn mean_over(rows: &[OptimumRow], f: impl Fn(&OptimumRow) -> f64) -> f64 {
    rows.iter().map(f).sum::<f64>() / rows.len() as f64
}

/// `scenario optimum --json`: `{"results": [{"patients", "beliefs",
/// "draw", "optimal", "method", "mechanisms": {name: value},
/// "standard_errors": {name: {"error", "trials"}}}, ...]}`; `method` is
/// `exact` or `monte-carlo`; with Poisson arrivals each result has its
/// `rate` too.
pub fn optimum_json(rows: &[OptimumRow]) -> Value {
    let results: Vec<Value> = rows
        .iter()
        .map(|r| {
            let method = if r.errors.is_empty() { "exact" } else { "monte-carlo" };
            let mut doc = json!({"patients": r.patients, "beliefs": r.beliefs, "draw": r.draw, "optimal": r.optimal,
                "method": method, "mechanisms": r.values, "standard_errors": r.errors});
            if let (Some(rate), Value::Object(map)) = (r.rate, &mut doc) {
                map.insert("rate".to_string(), json!(rate));
            }
            doc
        })
        .collect();
    json!({ "results": results })
}

/// One size, rate, belief mode and mechanism of `scenario optimum`'s
/// figure: the mean value over draws as a percentage of the mean optimum.
#[derive(Clone, Debug, PartialEq)]
pub struct OptimumPercentage {
    pub patients: u32,
    /// The Poisson arrival rate, if any.
    pub rate: Option<f64>,
    pub mechanism: String,
    pub beliefs: String,
    pub percent: f64,
}

/// Per size, rate, belief mode and mechanism: the mean value over draws as
/// a percentage of the mean optimum. `rows` come in chunks of the
/// scenario's draws, as `scenario optimum` makes them.
pub fn optimum_percentages(
    scenario: &crate::Scenario,
    mechanisms: &[auctioneer::Mechanism],
    rows: &[OptimumRow],
) -> Vec<OptimumPercentage> {
    let mut out = Vec::new();
    for chunk in rows.chunks(scenario.draws as usize) {
        let mean_opt = mean_over(chunk, |r| r.optimal);
        for m in mechanisms {
            let mean = mean_over(chunk, |r| r.value(m.name()));
            out.push(OptimumPercentage {
                patients: chunk[0].patients,
                rate: chunk[0].rate,
                mechanism: m.name().to_string(),
                beliefs: chunk[0].beliefs.clone(),
                percent: 100.0 * mean / mean_opt,
            });
        }
    }
    out
}

/// `scenario optimum`'s table: per size (and Poisson rate, in a first
/// column when the scenario has one), a row per draw, then the mean row
/// (mean value / mean optimum) and the gap row (mean of optimum - value).
pub fn optimum_table(
    scenario: &crate::Scenario,
    mechanisms: &[auctioneer::Mechanism],
    rows: &[OptimumRow],
) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{}: exact expected average reward per patient, and % of the optimum (mean rows: mean value / mean optimum; gap rows: mean of optimum - value)",
        scenario.name
    );
    if scenario.mechanisms.contains(&Method::Uct) {
        let _ = writeln!(
            out,
            "(uct is not listed: its policy is randomised, so it has no exact value; `scenario run` measures it)");
    }
    if rows.iter().any(|r| !r.errors.is_empty()) {
        let _ = writeln!(
            out,
            "(learned beliefs: the policy depends on the run's history, so its values are Monte Carlo means ± their standard error)"
        );
    }
    let rated = rows.iter().any(|r| r.rate.is_some());
    if rated {
        let _ = write!(out, "{:>6} ", "rate");
    }
    let _ = write!(
        out,
        "{:>4} {:>10} {:>5} {:>9}",
        "N", "beliefs", "draw", "optimal"
    );
    for m in mechanisms {
        let _ = write!(out, " {:>28}", m.name());
    }
    out.push('\n');
    let pct = |v: f64, opt: f64| {
        if opt.abs() > 1e-12 {
            100.0 * v / opt
        } else {
            f64::NAN
        }
    };
    let error = |r: &OptimumRow, m: &str| r.errors.get(m).and_then(|e| e["error"].as_f64());
    let cell = |v: f64, e: Option<f64>, pct: f64| match e {
        Some(e) => format!("{v:.3}±{e:.3} ({pct:.1}%)"),
        None => format!("{v:.3} ({pct:.1}%)"),
    };
    for chunk in rows.chunks(scenario.draws as usize) {
        let b = &chunk[0].beliefs;
        let rate = |out: &mut String| {
            if rated {
                let _ = write!(out, "{:>6} ", show_rate(chunk[0].rate));
            }
        };
        for row in chunk {
            let (n, d, opt, values) = (row.patients, row.draw, &row.optimal, &row.values);
            rate(&mut out);
            let _ = write!(out, "{n:>4} {b:>10} {d:>5} {opt:>9.3}");
            for m in mechanisms {
                let v = values[m.name()].as_f64().unwrap_or(f64::NAN);
                let _ = write!(out, " {:>28}", cell(v, error(row, m.name()), pct(v, *opt)));
            }
            out.push('\n');
        }
        let n = chunk[0].patients;
        let mean_opt = mean_over(chunk, |r| r.optimal);
        rate(&mut out);
        let _ = write!(out, "{n:>4} {b:>10} {:>5} {mean_opt:>9.3}", "mean");
        for m in mechanisms {
            let mean = mean_over(chunk, |r| r.value(m.name()));
            // The standard error of a mean of independent estimates.
            let e = chunk
                .iter()
                .map(|r| error(r, m.name()).map(|e| e * e))
                .sum::<Option<f64>>()
                .map(|v| v.sqrt() / chunk.len() as f64);
            // The ratio of the means: per-draw ratios blow up where a
            // draw's optimum is near zero.
            let mean_pct = pct(mean, mean_opt);
            let _ = write!(out, " {:>28}", cell(mean, e, mean_pct));
        }
        out.push('\n');
        // The ratio means little when the optimum is near zero or negative;
        // the gap to the optimum always does.
        rate(&mut out);
        let _ = write!(out, "{n:>4} {b:>10} {:>5} {:>9}", "gap", "");
        for m in mechanisms {
            let gap = mean_over(chunk, |r| r.optimal - r.value(m.name()));
            let _ = write!(out, " {:>28}", format!("{gap:.3}"));
        }
        out.push('\n');
    }
    out
}

/// One size, draw and belief mode of `scenario bound`: the Lagrangian
/// bound (the same for every mode) and each mechanism's Monte Carlo value
/// over the scenario's trials, with its standard error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoundRow {
    pub patients: u32,
    /// The point's other sizes, which a scenario may sweep too.
    pub resources: u32,
    pub pathway_length: u32,
    pub horizon: u32,
    pub rate: Option<f64>,
    pub beliefs: String,
    pub draw: u32,
    pub bound: crate::planners::bound::Bound,
    pub values: Map<String, Value>,
    pub errors: Map<String, Value>,
}

/// The share of the bound a value reaches is printed only where the bound
/// is at least this (reward per patient) and the value is not negative:
/// otherwise a ratio says nothing, and the gap alone is given.
pub const BOUND_SHARE_FLOOR: f64 = 1.0;

/// `scenario bound --json`.
pub fn bound_json(rows: &[BoundRow]) -> Value {
    let results: Vec<Value> = rows
        .iter()
        .map(|r| {
            let gaps: Map<String, Value> = r
                .values
                .iter()
                .map(|(m, v)| {
                    (
                        m.clone(),
                        json!(r.bound.bound - v.as_f64().unwrap_or(f64::NAN)),
                    )
                })
                .collect();
            let mut doc = json!({"patients": r.patients, "resources": r.resources,
                "pathway_length": r.pathway_length, "horizon": r.horizon,
                "beliefs": r.beliefs, "draw": r.draw, "bound": r.bound.bound, "unpriced": r.bound.unpriced,
                "iterations": r.bound.iterations, "delta": r.bound.delta, "exact": r.bound.exact,
                "mechanisms": r.values, "standard_errors": r.errors, "gaps": gaps});
            if let (Some(rate), Value::Object(map)) = (r.rate, &mut doc) {
                map.insert("rate".to_string(), json!(rate));
            }
            doc
        })
        .collect();
    json!({ "results": results })
}

/// `scenario bound`'s table: per size and belief mode, the mean bound over
/// draws and each mechanism's mean gap to it, with the share of the bound
/// its mean value reaches where the bound is at least
/// [`BOUND_SHARE_FLOOR`] and the value is not negative.
pub fn bound_table(
    scenario: &crate::Scenario,
    mechanisms: &[auctioneer::Mechanism],
    rows: &[BoundRow],
) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{}: Lagrangian upper bound on the optimal expected average reward per patient, mean over {} draws, and each mechanism's gap to it (bound - value, {} trials a draw; in parentheses value / bound where the bound is at least {BOUND_SHARE_FLOOR} and the value not negative)",
        scenario.name, scenario.draws, scenario.trials
    );
    let rated = rows.iter().any(|r| r.rate.is_some());
    // A swept M or K gets a column, so that no two rows look alike.
    let swept = |f: fn(&BoundRow) -> u32| rows.iter().any(|r| f(r) != f(&rows[0]));
    let (m_col, k_col) = (swept(|r| r.resources), swept(|r| r.pathway_length));
    if rated {
        let _ = write!(out, "{:>6} ", "rate");
    }
    if m_col {
        let _ = write!(out, "{:>4} ", "M");
    }
    if k_col {
        let _ = write!(out, "{:>4} ", "K");
    }
    let _ = write!(
        out,
        "{:>4} {:>10} {:>9} {:>6}",
        "N", "beliefs", "bound", "iters"
    );
    for m in mechanisms {
        let _ = write!(out, " {:>20}", m.name());
    }
    out.push('\n');
    for chunk in rows.chunks(scenario.draws as usize) {
        if rated {
            let _ = write!(out, "{:>6} ", show_rate(chunk[0].rate));
        }
        if m_col {
            let _ = write!(out, "{:>4} ", chunk[0].resources);
        }
        if k_col {
            let _ = write!(out, "{:>4} ", chunk[0].pathway_length);
        }
        let bound = chunk.iter().map(|r| r.bound.bound).sum::<f64>() / chunk.len() as f64;
        let iters = chunk.iter().map(|r| r.bound.iterations).max().unwrap_or(0);
        let _ = write!(
            out,
            "{:>4} {:>10} {bound:>9.3} {iters:>6}",
            chunk[0].patients, chunk[0].beliefs
        );
        for m in mechanisms {
            let value = chunk
                .iter()
                .map(|r| r.values[m.name()].as_f64().unwrap_or(f64::NAN))
                .sum::<f64>()
                / chunk.len() as f64;
            let cell = if bound >= BOUND_SHARE_FLOOR && value >= 0.0 {
                format!("{:.3} ({:.1}%)", bound - value, 100.0 * value / bound)
            } else {
                format!("{:.3}", bound - value)
            };
            let _ = write!(out, " {cell:>20}");
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(mechanism: &str, diff: f64, low: f64, high: f64) -> ResultRow {
        ResultRow {
            patients: 3,
            resources: 4,
            pathway_length: 4,
            horizon: 30,
            rate: None,
            beliefs: "paper".to_string(),
            mechanism: mechanism.to_string(),
            mean: 1.5,
            std: 0.25,
            draws: 10,
            trials: 100,
            seconds: 0.5,
            decisions: 7,
            step_seconds: 1e-6,
            against: "regret-iterative".to_string(),
            diff,
            diff_low: low,
            diff_high: high,
            diff_trials: 100,
        }
    }

    /// `inspect` describes every patient of named conditions of different
    /// lengths: its pathway, its condition's name and its states.
    #[test]
    fn inspect_describes_every_patient_of_named_conditions() {
        let s = crate::world::population::tests::named();
        for draw in 0..s.draws {
            let pop = Population::draw_in(s.seed, s.points()[0], &s.ward, draw).expect("valid");
            for i in 0..pop.n_patients() {
                let doc = inspect_json(&pop, i);
                assert_eq!(doc["pathway"], serde_json::json!(pop.patients[i].pathway));
                let named = &s.ward.conditions[pop.patients[i].condition];
                assert_eq!(doc["condition"], serde_json::json!(named.name));
                assert!(doc["states"].as_array().is_some_and(|a| !a.is_empty()));
            }
        }
    }

    /// A star exactly where the interval leaves out 0.
    #[test]
    fn paired_cells_mark_intervals_that_exclude_zero() {
        let cases: &[(ResultRow, &str)] = &[
            (row("regret-iterative", 0.0, 0.0, 0.0), "reference  "),
            (row("fcfs", -1.25, -2.0, -0.5), "-1.250 [-2.000, -0.500] *"),
            (row("fcfs", 0.75, 0.5, 1.0), "+0.750 [+0.500, +1.000] *"),
            (row("fcfs", -0.25, -0.5, 0.25), "-0.250 [-0.500, +0.250]  "),
            (row("fcfs", 0.25, 0.0, 0.5), "+0.250 [+0.000, +0.500]  "),
        ];
        for (r, expected) in cases {
            assert_eq!(paired_cell(r), *expected, "{r:?}");
        }
    }

    #[test]
    fn the_csv_appends_the_paired_columns_and_the_belief_mode() {
        let csv = results_csv(&[row("fcfs", -1.25, -2.0, -0.5)]);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(
            lines[0],
            "patients,resources,pathway_length,horizon,mechanism,mean,std,draws,trials,seconds,decisions,step_seconds,against,diff,diff_low,diff_high,diff_trials,beliefs"
        );
        assert_eq!(
            lines[1],
            "3,4,4,30,fcfs,1.5,0.25,10,100,0.5,7,0.000001,regret-iterative,-1.25,-2,-0.5,100,paper"
        );
    }

    /// With Poisson arrivals the rate is the CSV's last column and the
    /// table's first; without, neither has it.
    #[test]
    fn a_rate_is_the_csvs_last_column_and_the_tables_first() {
        let methods = [
            Method::Auction(auctioneer::Mechanism::RegretIterative),
            Method::Auction(auctioneer::Mechanism::Fcfs),
        ];
        let plain = [
            row("regret-iterative", 0.0, 0.0, 0.0),
            row("fcfs", -1.25, -2.0, -0.5),
        ];
        let rated: Vec<ResultRow> = [0.25, 2.0]
            .into_iter()
            .flat_map(|rate| {
                plain.iter().cloned().map(move |r| ResultRow {
                    rate: Some(rate),
                    ..r
                })
            })
            .collect();
        let csv = results_csv(&rated);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(
            lines[0],
            format!(
                "{},rate",
                results_csv(&plain).lines().next().expect("header")
            )
        );
        assert!(lines[1].ends_with(",paper,0.25"), "{}", lines[1]);
        assert!(lines[4].ends_with(",paper,2"), "{}", lines[4]);
        assert!(!results_csv(&plain).contains("rate"));
        let table = results_table("t", &methods, &rated);
        let text: Vec<&str> = table.lines().collect();
        assert!(text[1].starts_with("  rate    N"), "{table}");
        assert!(text[2].starts_with("  0.25    3   4   4    30"), "{table}");
        assert!(text[3].starts_with("     2    3"), "{table}");
        let plain_table = results_table("t", &methods, &plain);
        assert!(
            plain_table
                .lines()
                .nth(1)
                .is_some_and(|l| l.starts_with("   N   M")),
            "{plain_table}"
        );
        assert!(!plain_table.contains("rate"), "{plain_table}");
    }

    #[test]
    fn the_table_has_a_paired_block_naming_the_reference() {
        let methods = [
            Method::Auction(auctioneer::Mechanism::RegretIterative),
            Method::Auction(auctioneer::Mechanism::Fcfs),
        ];
        let rows = [
            row("regret-iterative", 0.0, 0.0, 0.0),
            row("fcfs", -1.25, -2.0, -0.5),
        ];
        let table = results_table("t", &methods, &rows);
        assert!(
            table.contains("paired difference from regret-iterative"),
            "{table}"
        );
        assert!(table.contains("-1.250 [-2.000, -0.500] *"), "{table}");
        assert!(table.contains("1.500 ± 0.250"), "{table}");
    }
}

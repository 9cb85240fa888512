//! Output documents: the JSON, CSV and tables the command line prints. Their
//! shapes are contracts that other tools read; see README.md.

use crate::experiment::ResultRow;
use crate::method::Method;
use crate::population::Population;
use crate::simulate::TrialOutcome;
use agent::model::{Category, ObtentionCase, ResourceState};
use protocol::Health;
use serde_json::{json, Map, Value};
use std::fmt::Write as _;

/// `scenario run --json`.
pub fn results_json(name: &str, rows: &[ResultRow]) -> Value {
    json!({ "scenario": name, "results": rows })
}

/// `scenario run --out DIR`: the same rows as CSV.
pub fn results_csv(rows: &[ResultRow]) -> String {
    let mut out = String::from(
        "patients,resources,pathway_length,horizon,mechanism,mean,std,draws,trials,seconds,decisions,step_seconds,beliefs\n",
    );
    for r in rows {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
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
            r.beliefs
        );
    }
    out
}

/// `scenario run`: one line per sweep point, one column per method, each
/// cell `mean ± std (seconds)`.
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
    let width = 26;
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
        let _ = write!(
            out,
            "{:>4} {:>3} {:>3} {:>5} {:>10}",
            r0.patients, r0.resources, r0.pathway_length, r0.horizon, r0.beliefs
        );
        for r in chunk {
            let cell = format!("{:.3} ± {:.3} ({:.2}s)", r.mean, r.std, r.seconds);
            let _ = write!(out, " {cell:>width$}");
        }
        out.push('\n');
    }
    out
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

/// `scenario inspect --json`: one patient's drawn model and solved MDP.
///
/// `states` lists, for every `t` in `0..tau`, every health level and every
/// resource state reachable at `t`, with `value` the expected future
/// reward (0 in the discharge state, where the patient earns nothing), and
/// `regret` and `bid_value` (`Q`) null where nothing is eligible.
pub fn inspect_json(population: &Population, index: usize) -> Value {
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
                    "had": s.had,
                    "have": u8::from(s.have),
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

/// One size and draw of `scenario optimum`: the exact optimum and each
/// mechanism's exact value (by name).
#[derive(Clone, Debug, PartialEq)]
pub struct OptimumRow {
    pub patients: u32,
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

/// `scenario optimum --json`: `{"results": [{"patients", "beliefs",
/// "draw", "optimal", "method", "mechanisms": {name: value},
/// "standard_errors": {name: {"error", "trials"}}}, ...]}`; `method` is
/// `exact` or `monte-carlo`.
pub fn optimum_json(rows: &[OptimumRow]) -> Value {
    let results: Vec<Value> = rows
        .iter()
        .map(|r| {
            let method = if r.errors.is_empty() { "exact" } else { "monte-carlo" };
            json!({"patients": r.patients, "beliefs": r.beliefs, "draw": r.draw, "optimal": r.optimal,
                "method": method, "mechanisms": r.values, "standard_errors": r.errors})
        })
        .collect();
    json!({ "results": results })
}

/// `scenario optimum`'s table: per size, a row per draw, then the mean
/// row (mean value / mean optimum) and the gap row (mean of optimum -
/// value).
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
        for row in chunk {
            let (n, d, opt, values) = (row.patients, row.draw, &row.optimal, &row.values);
            let _ = write!(out, "{n:>4} {b:>10} {d:>5} {opt:>9.3}");
            for m in mechanisms {
                let v = values[m.name()].as_f64().unwrap_or(f64::NAN);
                let _ = write!(out, " {:>28}", cell(v, error(row, m.name()), pct(v, *opt)));
            }
            out.push('\n');
        }
        let n = chunk[0].patients;
        let mean_opt = chunk.iter().map(|r| r.optimal).sum::<f64>() / chunk.len() as f64;
        let _ = write!(out, "{n:>4} {b:>10} {:>5} {mean_opt:>9.3}", "mean");
        for m in mechanisms {
            let mean = chunk
                .iter()
                .map(|r| r.values[m.name()].as_f64().unwrap_or(f64::NAN))
                .sum::<f64>()
                / chunk.len() as f64;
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
        let _ = write!(out, "{n:>4} {b:>10} {:>5} {:>9}", "gap", "");
        for m in mechanisms {
            let gap = chunk
                .iter()
                .map(|r| r.optimal - r.values[m.name()].as_f64().unwrap_or(f64::NAN))
                .sum::<f64>()
                / chunk.len() as f64;
            let _ = write!(out, " {:>28}", format!("{gap:.3}"));
        }
        out.push('\n');
    }
    out
}

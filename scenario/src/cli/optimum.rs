//! `scenario optimum`: the exact optimum and every mechanism's exact
//! value, for each size and draw of a small scenario.

use super::{
    bid_mechanisms, check_figure, input, load_with_text, per_size_draw_mode, print_json,
    shard_cells, shard_out, write_shard, ShardArgs,
};
use anyhow::Result;
use scenario::output::partial::Results;
use scenario::sim::shard::{in_report_order, Command};
use scenario::{output::report, sim::experiment, Method, Scenario};
use std::path::{Path, PathBuf};

/// The command's flags.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The scenario file (TOML); its sizes must be small (N up to 5 with
    /// K = 4: at most 20,000,000 joint states).
    pub file: PathBuf,
    #[arg(long)]
    pub json: bool,
    /// Also draw each mechanism's percentage of the optimum against N
    /// (a panel per belief mode and Poisson rate), SVG or PNG.
    #[arg(long, value_name = "FIG")]
    pub plot: Option<PathBuf>,
    /// With --shard: write the shard's rows to
    /// DIR/<scenario name>.optimum.<K>-of-<N>.shard.json for `scenario merge`.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub shard: ShardArgs,
}

/// The standard error `scenario optimum` aims for, for the mean over a
/// size's draws, where a mode has no exact value (`beliefs = "learned"`):
/// each draw's Monte Carlo estimate runs until its standard error is below
/// this times the square root of the number of draws (or the most trials
/// allowed).
const OPTIMUM_MC_ERROR: f64 = 0.02;
const OPTIMUM_MC_TRIALS: u32 = 200_000;

pub fn run(args: Args) -> Result<()> {
    let (file, json, plot) = (args.file.as_path(), args.json, args.plot.as_deref());
    use scenario::planners::optimum::{
        check_population, check_size, check_spaces, check_ward_size, expected_average_reward,
        Objective,
    };
    let (scenario, text) = load_with_text(file)?;
    let shard = args.shard.resolve()?;
    shard_out(
        shard,
        args.out.as_deref(),
        &[("--json", json), ("--plot", plot.is_some())],
    )?;
    check_figure("--plot", plot)?;
    // Refused before anything runs, point by point so that the first size
    // refused is the one named: a size the solver does not take on, or one
    // this machine cannot hold. Every pathway of K positions has at least
    // the chain's states: on the paper's ward (docs/model.md §1.3) and
    // without named conditions every pathway has K positions; named ones
    // may be shorter. Beyond the paper's ward each draw's own states are then counted, before anything
    // is solved.
    let mut counted = std::collections::HashSet::new();
    for point in &scenario.points() {
        // The draws are the sizes' alone (a rate or belief mode is no
        // stream coordinate): each is counted once.
        if !counted.insert(point.point) {
            continue;
        }
        let n = point.point.patients as usize;
        let shortest = scenario
            .ward
            .conditions
            .iter()
            .map(|c| c.pathway.len() as u32)
            .min();
        match shortest {
            None => check_size(n, point.point.pathway_length),
            Some(shortest) => check_ward_size(n, shortest),
        }
        .map_err(|e| input(format!("{}: {e}", file.display())))?;
        if scenario.ward.is_spec() {
            continue;
        }
        let per_resource = scenario.ward.durations.of(point.point.resources);
        for draw in 0..scenario.draws {
            let checked =
                match scenario::sim::budget::draw_spaces(&scenario, *point, &per_resource, draw) {
                    Some((spaces, ks)) => {
                        check_spaces(draw, &spaces, &ks).map_err(|e| e.to_string())
                    }
                    // A draw that cannot be made is drawn as the run draws
                    // it, for its error.
                    None => {
                        scenario::sim::calibrate::draw(scenario.seed, *point, &scenario.ward, draw)
                            .map_err(|e| e.to_string())
                            .and_then(|p| check_population(&p).map_err(|e| e.to_string()))
                    }
                };
            checked.map_err(|e| input(format!("{}: {e}", file.display())))?;
        }
    }
    scenario::sim::budget::check_optimum(file, &scenario)?;
    let mechanisms = bid_mechanisms(&scenario);
    // The optimum does not depend on the belief mode: solve it once per
    // size and draw, and evaluate every mode's policies beside it.
    let mut optimal = f64::NAN;
    let cells = shard_cells(file, &scenario, Command::Optimum, shard);
    let tagged = per_size_draw_mode(file, &scenario, &cells, |size, draw, first, population| {
        if first {
            optimal = expected_average_reward(population, Objective::Optimal)
                .map_err(|e| input(format!("{}: {e}", file.display())))?;
        }
        let mode = population.point.beliefs;
        let mut values = serde_json::Map::new();
        let mut errors = serde_json::Map::new();
        let per_draw_error = OPTIMUM_MC_ERROR * f64::from(scenario.draws).sqrt();
        for &m in &mechanisms {
            // The heuristics never read a policy: every mode is
            // theirs exactly.
            if mode.stationary() || m.uses_attributes() {
                let v = expected_average_reward(population, Objective::Policy(m))?;
                values.insert(m.name().to_string(), serde_json::json!(v));
            } else {
                let e = experiment::monte_carlo(
                    population,
                    Method::Auction(m),
                    per_draw_error,
                    OPTIMUM_MC_TRIALS,
                )?;
                values.insert(m.name().to_string(), serde_json::json!(e.mean));
                errors.insert(
                    m.name().to_string(),
                    serde_json::json!({"error": e.error, "trials": e.trials}),
                );
            }
        }
        Ok(report::OptimumRow {
            patients: size.point.patients,
            rate: scenario.ward.rate_of(&size),
            beliefs: mode.name().to_string(),
            draw,
            optimal,
            values,
            errors,
        })
    })?;
    if let (Some(shard), Some(out)) = (shard, args.out.as_deref()) {
        let results = Results::Optimum(tagged);
        return write_shard(file, &text, &scenario, shard, cells, results, out);
    }
    emit(&scenario, &in_report_order(tagged), json, plot)
}

/// The document of `scenario optimum` from its rows, in the reports'
/// order: the figure, then the JSON or the table. `scenario merge` prints
/// a sharded run's with it.
pub(crate) fn emit(
    scenario: &Scenario,
    rows: &[report::OptimumRow],
    json: bool,
    plot: Option<&Path>,
) -> Result<()> {
    let mechanisms = bid_mechanisms(scenario);
    if let Some(fig) = plot {
        let points = report::optimum_percentages(scenario, &mechanisms, rows);
        scenario::output::plot::plot_optimum_percent(scenario, &points, fig)?;
    }
    if json {
        return print_json(&report::optimum_json(rows));
    }
    print!("{}", report::optimum_table(scenario, &mechanisms, rows));
    Ok(())
}

//! `scenario simulate`: one trial of one method, every reward and
//! allocation, and its timeline figure.

use super::{check_figure, input, method, population, print_json, SizeArgs};
use anyhow::Result;
use scenario::world::trial::{self};
use scenario::{output::report, Method, Scenario, Simulator};
use std::path::{Path, PathBuf};

/// One trial of one mechanism on one draw: what `simulate` and `launch` share.
#[derive(clap::Args, Debug)]
pub struct TrialArgs {
    /// The scenario file (TOML).
    pub(crate) file: PathBuf,
    #[command(flatten)]
    pub(crate) size: SizeArgs,
    /// The mechanism, by name (regret-iterative, fcfs, ...).
    #[arg(long)]
    pub(crate) mechanism: String,
    /// The draw index, below the scenario's `draws`.
    #[arg(long)]
    pub(crate) draw: u32,
    /// The trial index, below the scenario's `trials`.
    #[arg(long)]
    pub(crate) trial: u32,
    /// Print exactly one JSON document (`launch` prints the one `simulate`
    /// prints).
    #[arg(long)]
    pub(crate) json: bool,
    /// Also draw the trial as a ward timeline to FILE (.svg or .png): a row
    /// per patient with its health at each step, its resource uses, its
    /// arrival and its discharge.
    #[arg(long, value_name = "FILE")]
    pub(crate) plot: Option<PathBuf>,
}

pub fn run(args: TrialArgs) -> Result<()> {
    let args = &args;
    let TrialArgs {
        file,
        size,
        mechanism,
        draw,
        trial,
        json,
        plot,
    } = args;
    let (file, draw, trial, json) = (file.as_path(), *draw, *trial, *json);
    let scenario = Scenario::load(file)?;
    check_figure("--plot", plot.as_deref())?;
    let method = method(mechanism)?;
    trial::check_trial(file, &scenario, trial)?;
    if method == Method::Uct {
        scenario::planners::uct::check_patients(size.patients)
            .map_err(|m| input(format!("--patients: {m}")))?;
    }
    let population = population(file, &scenario, size, draw)?;
    let outcome = Simulator::with_uct(scenario.uct).run(&population, method, trial, true)?;
    if json {
        print_json(&report::simulate_json(
            size.patients,
            method,
            draw,
            trial,
            &outcome,
        ))?;
    } else {
        print!(
            "{}",
            report::trial_text(size.patients, method, draw, trial, &outcome)
        );
    }
    // The figure comes last, so that one that cannot be written loses none
    // of the trial printed above.
    if let Some(fig) = plot {
        let names = (0..population.n_resources())
            .map(|r| scenario.ward.name(r))
            .collect();
        let ward = WardFacts {
            durations: &population.durations,
            arrivals: &population.arrivals,
            names,
        };
        draw_timeline(&population.point, method, draw, trial, &outcome, &ward, fig)?;
    }
    Ok(())
}

/// What a timeline draws of the ward: each resource's duration and label,
/// each patient's arrival (empty: one step each, everybody at step 0).
pub(crate) struct WardFacts<'a> {
    pub(crate) durations: &'a [u32],
    pub(crate) arrivals: &'a [u32],
    pub(crate) names: Vec<String>,
}

/// `--plot FILE` of `simulate` and `launch`: the trial's ward timeline.
pub(crate) fn draw_timeline(
    point: &scenario::SweepPoint,
    method: Method,
    draw: u32,
    trial: u32,
    outcome: &scenario::TrialOutcome,
    ward: &WardFacts,
    fig: &Path,
) -> Result<()> {
    use scenario::output::timeline::{self, Timeline};
    let mut timeline = Timeline::of_trial(
        point,
        method,
        draw,
        trial,
        outcome,
        ward.durations,
        ward.arrivals,
    );
    if !ward.names.is_empty() {
        timeline.resource_names = ward.names.clone();
    }
    timeline::draw_timeline(&timeline, fig)?;
    Ok(())
}

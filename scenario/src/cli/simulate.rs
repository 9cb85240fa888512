//! `scenario simulate`: one trial of one method, every reward and
//! allocation, and its timeline figure.

use super::{print_json, SizeArgs};
use anyhow::Result;
use scenario::commands::simulate;
use scenario::Method;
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
    let request = simulate::Request {
        file: &args.file,
        size: args.size.flags(),
        mechanism: &args.mechanism,
        draw: args.draw,
        trial: args.trial,
        plot: args.plot.as_deref(),
    };
    let run = simulate::run(&request)?;
    if args.json {
        print_json(&run.document())?;
    } else {
        print!("{}", run.text());
    }
    // The figure comes last, so that one that cannot be written loses none
    // of the trial printed above.
    if let Some(fig) = &args.plot {
        let population = &run.population;
        let names = (0..population.n_resources())
            .map(|r| run.scenario.ward.name(r))
            .collect();
        let ward = WardFacts {
            durations: &population.durations,
            arrivals: &population.arrivals,
            names,
        };
        draw_timeline(
            &population.point,
            run.method,
            args.draw,
            args.trial,
            &run.outcome,
            &ward,
            fig,
        )?;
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

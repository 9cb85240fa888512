//! What the commands share: the size flags, the one-line input error
//! (exit status 2), the JSON printer and the checks of flags several
//! commands take. Each command is a file of its own, with its flags
//! (`Args`) and its `run`.

pub mod allocate;
pub mod bound;
pub mod collect;
pub mod deploy;
pub mod inspect;
pub mod launch;
pub mod optimum;
pub mod replay;
pub mod router;
pub mod run;
pub mod simulate;
pub mod soak;
pub mod wait_step;

use agent::belief::BeliefMode;
use anyhow::{bail, Result};
use auctioneer::Mechanism;
use indicatif::{ProgressBar, ProgressDrawTarget};
use scenario::world::trial::{self, FlagError, Sizes, Trial};
use scenario::{Method, Population, Scenario};
use std::io::{IsTerminal, Write};
use std::path::Path;

/// The size of the population to draw.
#[derive(clap::Args, Debug)]
pub(crate) struct SizeArgs {
    /// The number of patients N.
    #[arg(long)]
    pub(crate) patients: u32,
    /// The number of resources M; needed only when the scenario sweeps it.
    #[arg(long)]
    pub(crate) resources: Option<u32>,
    /// The pathway length K; needed only when the scenario sweeps it.
    #[arg(long)]
    pub(crate) pathway_length: Option<u32>,
    /// The belief mode (paper, learned, calibrated); needed only when the
    /// scenario sweeps `beliefs`.
    #[arg(long)]
    pub(crate) beliefs: Option<String>,
    /// The Poisson arrival rate, patients per step (any valid rate, like
    /// --patients); needed only when the scenario sweeps `[arrivals] rate`.
    #[arg(long, value_name = "R", allow_negative_numbers = true)]
    pub(crate) rate: Option<f64>,
}

impl SizeArgs {
    pub(crate) fn sizes(&self) -> Result<Sizes, FlagError> {
        let beliefs = match &self.beliefs {
            None => None,
            Some(name) => Some(
                name.parse::<BeliefMode>()
                    .map_err(|e| FlagError(format!("--beliefs: {e}")))?,
            ),
        };
        Ok(Sizes {
            patients: self.patients,
            resources: self.resources,
            pathway_length: self.pathway_length,
            beliefs,
            rate: self.rate,
        })
    }
}

/// An error in what the user gave (a flag, or a flag against the
/// scenario): exit status 2.
pub(crate) fn input(msg: impl Into<String>) -> anyhow::Error {
    FlagError(msg.into()).into()
}

pub(crate) fn print_json(value: &serde_json::Value) -> Result<()> {
    let mut stdout = std::io::stdout().lock();
    serde_json::to_writer(&mut stdout, value)?;
    writeln!(stdout)?;
    Ok(())
}

/// Refuses a figure `flag` names unless it ends in .svg or .png, before
/// any work is done.
pub(crate) fn check_figure(flag: &str, path: Option<&Path>) -> Result<()> {
    match path {
        Some(p) if !matches!(p.extension().and_then(|e| e.to_str()), Some("svg" | "png")) => {
            bail!(input(format!(
                "{flag}: {} must end in .svg or .png",
                p.display()
            )))
        }
        _ => Ok(()),
    }
}

pub(crate) fn method(name: &str) -> Result<Method> {
    Method::from_name(name).ok_or_else(|| {
        input(format!(
            "--mechanism: unknown mechanism \"{name}\" (known: {})",
            Method::names().join(", ")
        ))
    })
}

/// The population for the size flags, checked against the scenario.
pub(crate) fn population(
    file: &Path,
    scenario: &Scenario,
    size: &SizeArgs,
    draw: u32,
) -> Result<Population> {
    let point = trial::point(file, scenario, size.sizes()?)?;
    trial::check_draw(file, scenario, draw)?;
    scenario::sim::budget::check_trial(file, scenario, point, true)?;
    scenario::sim::calibrate::draw(scenario.seed, point, &scenario.ward, draw)
        .map_err(|e| input(format!("{}: {e}", file.display())))
}

/// The bid mechanisms a scenario lists (UCT's policy is randomised: it has
/// no exact value and no place beside a bound).
pub(crate) fn bid_mechanisms(scenario: &Scenario) -> Vec<Mechanism> {
    scenario
        .mechanisms
        .iter()
        .filter_map(|m| match m {
            Method::Auction(m) => Some(*m),
            Method::Uct => None,
        })
        .collect()
}

/// `row(size, draw, first, population)` for each size (once, whatever the
/// belief modes), draw and belief mode, in the order the reports read:
/// by size, then mode, then draw. Within a draw the modes come in file
/// order, and `first` is true for the first, so that what does not depend
/// on the mode is computed once per size and draw. A progress bar counts
/// sizes x draws on a terminal.
pub(crate) fn per_size_draw_mode<R>(
    file: &Path,
    scenario: &Scenario,
    mut row: impl FnMut(scenario::SweepPoint, u32, bool, &Population) -> Result<R>,
) -> Result<Vec<R>> {
    let sizes: Vec<_> = scenario
        .points()
        .into_iter()
        .filter(|p| p.beliefs == scenario.beliefs[0])
        .collect();
    let total = sizes.len() as u64 * u64::from(scenario.draws);
    let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
    if !std::io::stderr().is_terminal() {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    let mut rows = Vec::new();
    for size in &sizes {
        let mut by_mode: Vec<Vec<R>> = (0..scenario.beliefs.len()).map(|_| Vec::new()).collect();
        for draw in 0..scenario.draws {
            for (mi, &mode) in scenario.beliefs.iter().enumerate() {
                let population = scenario::sim::calibrate::draw(
                    scenario.seed,
                    size.with_beliefs(mode),
                    &scenario.ward,
                    draw,
                )
                .map_err(|e| input(format!("{}: {e}", file.display())))?;
                by_mode[mi].push(row(*size, draw, mi == 0, &population)?);
            }
            bar.inc(1);
        }
        rows.extend(by_mode.into_iter().flatten());
    }
    bar.finish_and_clear();
    Ok(rows)
}

/// The bid mechanism a networked run uses: UCT reads every model, so it
/// cannot be deployed.
pub(crate) fn bid_mechanism(name: &str) -> Result<(Method, auctioneer::Mechanism)> {
    let method = method(name)?;
    match method {
        Method::Auction(m) => Ok((method, m)),
        Method::Uct => bail!(input(format!(
            "--mechanism: {method} is a centralised planner that reads every patient's model; only the bid mechanisms run as processes"
        ))),
    }
}

pub(crate) fn model_overrides(
    specs: &[String],
    trial: &Trial,
) -> Result<Vec<scenario::live::deploy::ModelOverride>> {
    let mut out: Vec<scenario::live::deploy::ModelOverride> = Vec::new();
    for spec in specs {
        let o = scenario::live::deploy::ModelOverride::parse(spec, trial).map_err(input)?;
        if out.iter().any(|x| x.patient == o.patient) {
            bail!(input(format!(
                "--model: patient {} is given twice",
                o.patient
            )));
        }
        out.push(o);
    }
    Ok(out)
}

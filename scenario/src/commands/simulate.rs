//! `scenario simulate`: one trial of one method on one draw, every reward
//! and allocation.

use super::flags::{check_figure, input, method, population, SizeFlags};
use crate::output::report;
use crate::planners::uct::{self, UctConfig};
use crate::world::trial;
use crate::{Method, Population, Scenario, Simulator, TrialOutcome};
use anyhow::Result;
use serde_json::Value;
use std::path::Path;

/// What `scenario simulate` is given.
#[derive(Clone, Debug)]
pub struct Request<'a> {
    pub file: &'a Path,
    pub size: SizeFlags,
    pub mechanism: &'a str,
    pub draw: u32,
    pub trial: u32,
    /// `--plot FILE`, checked here; the figure is the caller's to draw.
    pub plot: Option<&'a Path>,
}

/// One trial run: what `simulate` prints and draws.
#[derive(Debug)]
pub struct Simulated {
    pub scenario: Scenario,
    pub method: Method,
    pub population: Population,
    /// `--patients`, as the documents name it.
    pub patients: u32,
    pub trial: u32,
    pub outcome: TrialOutcome,
}

impl Simulated {
    /// `scenario simulate --json`'s document.
    pub fn document(&self) -> Value {
        report::simulate_json(
            self.patients,
            self.method,
            self.population.draw,
            self.trial,
            &self.outcome,
        )
    }

    /// `scenario simulate`'s table.
    pub fn text(&self) -> String {
        report::trial_text(
            self.patients,
            self.method,
            self.population.draw,
            self.trial,
            &self.outcome,
        )
    }
}

/// The checks of `scenario simulate`, in its order, and the trial.
pub fn run(request: &Request<'_>) -> Result<Simulated> {
    let file = request.file;
    let scenario = Scenario::load(file)?;
    check_figure("--plot", request.plot)?;
    let method = method(request.mechanism)?;
    trial::check_trial(file, &scenario, request.trial)?;
    check_size(method, request.size.patients)?;
    let population = population(file, &scenario, &request.size, request.draw)?;
    let outcome =
        Simulator::with_uct(scenario.uct).run(&population, method, request.trial, true)?;
    Ok(Simulated {
        scenario,
        method,
        population,
        patients: request.size.patients,
        trial: request.trial,
        outcome,
    })
}

/// One trial of a population already drawn: `scenario simulate --json`'s
/// document for it.
pub fn of_population(
    population: &Population,
    uct: UctConfig,
    method: Method,
    trial: u32,
) -> Result<Value> {
    check_size(method, population.n_patients() as u32)?;
    let outcome = Simulator::with_uct(uct).run(population, method, trial, true)?;
    Ok(report::simulate_json(
        population.n_patients() as u32,
        method,
        population.draw,
        trial,
        &outcome,
    ))
}

/// UCT's limit on the patients it plans for.
fn check_size(method: Method, patients: u32) -> Result<()> {
    if method == Method::Uct {
        uct::check_patients(patients).map_err(|m| input(format!("--patients: {m}")))?;
    }
    Ok(())
}

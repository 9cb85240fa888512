//! What several commands take, checked: the size flags, a mechanism by
//! name, the population they draw and a figure's file name; and the
//! one-line error of a bad input (the command line's exit status 2).

use crate::sim::{budget, calibrate};
use crate::world::trial::{self, FlagError, Sizes};
use crate::{Method, Population, Scenario};
use agent::belief::BeliefMode;
use anyhow::{bail, Result};
use auctioneer::Mechanism;
use std::path::Path;

/// The size flags (`--patients`, `--resources`, `--pathway-length`,
/// `--beliefs`, `--rate`) as given, before the scenario resolves them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SizeFlags {
    pub patients: u32,
    pub resources: Option<u32>,
    pub pathway_length: Option<u32>,
    /// The belief mode by name, parsed by [`SizeFlags::sizes`].
    pub beliefs: Option<String>,
    pub rate: Option<f64>,
}

impl SizeFlags {
    /// The sizes, with the belief mode parsed.
    pub fn sizes(&self) -> Result<Sizes, FlagError> {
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
/// scenario): the command line's exit status 2.
pub fn input(msg: impl Into<String>) -> anyhow::Error {
    FlagError(msg.into()).into()
}

/// `--mechanism NAME`: any method the scenario may compare.
pub fn method(name: &str) -> Result<Method> {
    Method::from_name(name).ok_or_else(|| {
        input(format!(
            "--mechanism: unknown mechanism \"{name}\" (known: {})",
            Method::names().join(", ")
        ))
    })
}

/// The bid mechanisms a scenario lists (UCT's policy is randomised: it has
/// no exact value and no place beside a bound).
pub fn bid_mechanisms(scenario: &Scenario) -> Vec<Mechanism> {
    scenario
        .mechanisms
        .iter()
        .filter_map(|m| match m {
            Method::Auction(m) => Some(*m),
            Method::Uct => None,
        })
        .collect()
}

/// Refuses a figure `flag` names unless it ends in .svg or .png, before
/// any work is done.
pub fn check_figure(flag: &str, path: Option<&Path>) -> Result<()> {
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

/// The population for the size flags, checked against the scenario.
pub fn population(
    file: &Path,
    scenario: &Scenario,
    size: &SizeFlags,
    draw: u32,
) -> Result<Population> {
    let point = trial::point(file, scenario, size.sizes()?)?;
    drawn(file, scenario, point, draw)
}

/// The population of the scenario's `index`-th sweep point
/// ([`Scenario::points`] order).
pub fn population_at(
    file: &Path,
    scenario: &Scenario,
    index: usize,
    draw: u32,
) -> Result<Population> {
    let points = scenario.points();
    let Some(&point) = points.get(index) else {
        bail!(input(format!(
            "point: {index} is out of range: {} has {} sweep points (0..{})",
            file.display(),
            points.len(),
            points.len()
        )));
    };
    drawn(file, scenario, point, draw)
}

/// Draw `draw` of `point`, its index and its memory checked first.
fn drawn(
    file: &Path,
    scenario: &Scenario,
    point: crate::SweepPoint,
    draw: u32,
) -> Result<Population> {
    trial::check_draw(file, scenario, draw)?;
    budget::check_trial(file, scenario, point, true)?;
    calibrate::draw(scenario.seed, point, &scenario.ward, draw)
        .map_err(|e| input(format!("{}: {e}", file.display())))
}

//! Scenario files: TOML parsed into a validated [`Scenario`] before anything
//! runs. Every error names the file, the field and the value, on one line.
//!
//! ```toml
//! name = "paper-a"
//! patients = [2, 3, 4]        # one value, or a list to sweep
//! resources = 4               # M: one value or a list
//! conditions = 4              # D
//! pathway_length = 4          # K: one value or a list, never above M
//! horizon = "10N"             # a number of steps, or a multiple of N
//! draws = 10
//! trials = 100
//! mechanisms = ["regret-iterative", "fcfs"]
//! seed = 2013
//! beliefs = "paper"           # "paper", "learned", "calibrated", "priced", or a list
//!
//! [priced]                    # only read with beliefs = "priced"
//! every = 1                   # re-solve the prices every this many steps (0: once)
//! rounds = 40                 # tâtonnement rounds per solve
//! step = 1.0                  # the first round's price step
//!
//! [uct]                       # only read when `mechanisms` lists "uct"
//! rollouts = 2000             # per decision (deterministic), or
//! # milliseconds = 500        # per decision (machine-dependent)
//! exploration = 1.0           # UCB1 constant, in units of the return spread
//! threads = 1                 # independent trees (root parallelism)
//!
//! [arrivals]                  # beyond the paper (docs/model.md): either
//! rate = [0.25, 0.8, 2.0]     # Poisson, patients per step: one value or a list to sweep
//! # steps = [0, 0, 3, 5]      # or each patient's arrival step
//! ```
//!
//! The file is read in two steps: serde reads it into the shapes of `raw`,
//! which declare its tables and keys, and the validation below, `uct` and
//! `ward` then check each value in a fixed order, the first fault refusing
//! the file.

pub mod bids;
pub mod method;
mod priced;
mod raw;
mod sweep;
#[cfg(test)]
mod tests;
mod tree;
mod uct;
mod values;
mod ward;

pub use sweep::{Horizon, Point, SweepPoint};
pub use uct::{check_patients, Budget, UctConfig, MAX_PATIENTS};
pub use ward::{
    check_rate, Arrivals, NamedCondition, PerResource, Ward, MAX_ARRIVAL_STEP, MAX_PATHWAY,
    MAX_PATIENT_STATES,
};

use agent::belief::BeliefMode;
use method::Method;
use protocol::input::{one_line, InputError};
use raw::Deferred;
use std::path::Path;
use tree::Leaf;
use values::{belief_list, horizon, mechanisms, positive, positive_list, show};

/// A validated scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub patients: Vec<u32>,
    pub resources: Vec<u32>,
    pub conditions: u32,
    pub pathway_length: Vec<u32>,
    pub horizon: Horizon,
    pub draws: u32,
    pub trials: u32,
    pub mechanisms: Vec<Method>,
    pub seed: u64,
    /// UCT's settings; the defaults when the file has no `[uct]` table.
    pub uct: UctConfig,
    /// The patients' obtention belief modes swept (`beliefs`; `["paper"]`
    /// when absent).
    pub beliefs: Vec<BeliefMode>,
    /// The tâtonnement's settings (`[priced]`; read by `beliefs =
    /// "priced"` only, the defaults when absent).
    pub priced: protocol::prices::PriceSettings,
    /// The ward beyond the paper (`[ward]`, `[arrivals]`; docs/model.md
    /// §10, "Wards beyond the paper"): the paper's ward when both tables
    /// are absent.
    pub ward: Ward,
}

impl Scenario {
    /// Every point of the sweep: the Poisson arrival rate (outermost, so
    /// that each rate's points are one block, in the order a file of that
    /// rate alone gives them), then patients, then resources, then pathway
    /// length, then belief mode, each in file order.
    pub fn points(&self) -> Vec<SweepPoint> {
        let rates: Vec<Option<f64>> = match self.ward.rates() {
            [] => vec![None],
            rates => rates.iter().copied().map(Some).collect(),
        };
        let mut out = Vec::new();
        for &rate in &rates {
            for &n in &self.patients {
                for &m in &self.resources {
                    for &k in &self.pathway_length {
                        for &b in &self.beliefs {
                            out.push(self.point(n, m, k).with_beliefs(b).with_rate(rate));
                        }
                    }
                }
            }
        }
        out
    }

    /// The point for explicit sizes (which need not be in the sweep), with
    /// the scenario's first belief mode and first arrival rate.
    pub fn point(&self, patients: u32, resources: u32, pathway_length: u32) -> SweepPoint {
        SweepPoint {
            point: Point {
                patients,
                resources,
                conditions: self.conditions,
                pathway_length,
            },
            horizon: self.horizon.steps(patients),
            beliefs: self.beliefs.first().copied().unwrap_or_default(),
            rate: self.ward.rates().first().copied(),
            priced: self.priced,
        }
    }

    /// Parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, InputError> {
        let text = std::fs::read_to_string(path).map_err(|e| InputError {
            file: path.to_path_buf(),
            field: None,
            message: format!("cannot read the file: {e}"),
        })?;
        Scenario::parse(&text, path)
    }

    /// Parses and validates scenario text; `path` names it in errors and
    /// gives the default name.
    pub fn parse(text: &str, path: &Path) -> Result<Scenario, InputError> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            let place = e
                .span()
                .map(|span| {
                    let (line, col) = line_col(text, span.start);
                    format!(" at line {line} column {col}")
                })
                .unwrap_or_default();
            InputError {
                file: path.to_path_buf(),
                field: None,
                message: format!("not valid TOML{place}: {}", one_line(e.message())),
            }
        })?;
        let err = |field: &str, message: String| InputError {
            file: path.to_path_buf(),
            field: Some(field.to_string()),
            message,
        };
        // The top level is a table like the nested ones, at no field.
        let raw = Deferred::<raw::Scenario>::new(toml::Value::Table(table))
            .open("")
            .map_err(|(f, m)| err(&f, m))?;
        let name = match raw.name.as_deref() {
            None => path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "scenario".to_string()),
            Some(toml::Value::String(s)) if !s.trim().is_empty() => s.clone(),
            Some(v) => {
                return Err(err(
                    "name",
                    format!("expected a non-empty string, found {}", show(v)),
                ))
            }
        };
        let patients = positive_list(required(&raw.patients, "patients", path)?)
            .map_err(|m| err("patients", m))?;
        // Named conditions (`[[ward.condition]]`) fix the resources (the
        // names), the conditions and the pathway length (the longest
        // pathway): the three may then be left out, and are checked below.
        let named = ward::named_resources(raw.ward.as_ref()).map_err(|(f, m)| err(&f, m))?;
        let resources = match (&raw.resources, named) {
            (None, Some(m)) => vec![m],
            _ => positive_list(required(&raw.resources, "resources", path)?)
                .map_err(|m| err("resources", m))?,
        };
        let conditions = match (&raw.conditions, named) {
            (None, Some(_)) => None,
            _ => Some(
                positive(required(&raw.conditions, "conditions", path)?)
                    .map_err(|m| err("conditions", m))?,
            ),
        };
        let pathway_length = match (&raw.pathway_length, named) {
            (None, Some(_)) => Vec::new(),
            _ => positive_list(required(&raw.pathway_length, "pathway_length", path)?)
                .map_err(|m| err("pathway_length", m))?,
        };
        for &k in &pathway_length {
            if k > protocol::ward::MAX_PATHWAY_LENGTH {
                return Err(err(
                    "pathway_length",
                    format!(
                        "{k} is more than {}: a patient's resource state is a set of at most {} positions",
                        protocol::ward::MAX_PATHWAY_LENGTH,
                        protocol::ward::MAX_PATHWAY_LENGTH
                    ),
                ));
            }
            for &m in &resources {
                if k > m {
                    return Err(err(
                        "pathway_length",
                        format!("{k} is larger than resources = {m}: a pathway holds distinct resources"),
                    ));
                }
            }
        }
        let horizon =
            horizon(required(&raw.horizon, "horizon", path)?).map_err(|m| err("horizon", m))?;
        let draws = positive(required(&raw.draws, "draws", path)?).map_err(|m| err("draws", m))?;
        let trials =
            positive(required(&raw.trials, "trials", path)?).map_err(|m| err("trials", m))?;
        let mechanisms = mechanisms(required(&raw.mechanisms, "mechanisms", path)?)
            .map_err(|m| err("mechanisms", m))?;
        let seed = match required(&raw.seed, "seed", path)? {
            toml::Value::Integer(i) if *i >= 0 => *i as u64,
            v => {
                return Err(err(
                    "seed",
                    format!("expected a non-negative integer, found {}", show(v)),
                ))
            }
        };
        let uct = uct::read(raw.uct.as_ref()).map_err(|(f, m)| err(&f, m))?;
        let beliefs = match &raw.beliefs {
            None => vec![BeliefMode::Paper],
            Some(v) => belief_list(v).map_err(|m| err("beliefs", m))?,
        };
        let priced = priced::read(raw.priced.as_ref()).map_err(|(f, m)| err(&f, m))?;
        if mechanisms.contains(&Method::Uct) {
            for &n in &patients {
                check_patients(n).map_err(|m| err("patients", m))?;
            }
        }
        let ward = ward::read(
            raw.ward.as_ref(),
            raw.arrivals.as_ref(),
            &resources,
            &patients,
            &pathway_length,
        )
        .map_err(|(f, m)| err(&f, m))?;
        let (conditions, pathway_length) = if ward.conditions.is_empty() {
            (conditions.unwrap_or_default(), pathway_length)
        } else {
            ward::named_sizes(&ward, &resources, conditions, &pathway_length)
                .map_err(|(f, m)| err(f, m))?
        };
        if let Some(feature) = ward.feature() {
            if let Some(mode) = beliefs.iter().find(|&&b| b != BeliefMode::Paper) {
                return Err(err(
                    "beliefs",
                    format!("\"{mode}\" is defined for the paper's ward only, and this scenario has {feature} (docs/model.md \"Where each part stands\")"),
                ));
            }
        }
        if let Some(t) = uct.trials {
            if t > trials {
                return Err(err(
                    "uct.trials",
                    format!("{t} is more than the scenario's trials = {trials}"),
                ));
            }
        }
        Ok(Scenario {
            name,
            patients,
            resources,
            conditions,
            pathway_length,
            horizon,
            draws,
            trials,
            mechanisms,
            seed,
            uct,
            beliefs,
            priced,
            ward,
        })
    }
}

/// The value of a key the file must give.
fn required<'a>(
    value: &'a Option<Leaf>,
    field: &str,
    path: &Path,
) -> Result<&'a toml::Value, InputError> {
    value.as_deref().ok_or_else(|| InputError {
        file: path.to_path_buf(),
        field: Some(field.to_string()),
        message: "missing".to_string(),
    })
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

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
//! beliefs = "paper"           # "paper", "learned", "calibrated", or a list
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

pub mod bids;
pub mod method;

use agent::belief::BeliefMode;
use method::Method;
use protocol::input::{one_line, InputError};
use std::fmt;
use std::path::Path;

/// The parameters that identify one point of a scenario's sweep: part of
/// every random stream's key (`world::seed`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Point {
    pub patients: u32,
    pub resources: u32,
    pub conditions: u32,
    pub pathway_length: u32,
}

/// The horizon `tau`: fixed, or proportional to the number of patients.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Horizon {
    Steps(u32),
    PerPatient(u32),
}

impl Horizon {
    pub fn steps(self, n_patients: u32) -> u32 {
        match self {
            Horizon::Steps(s) => s,
            Horizon::PerPatient(k) => k.saturating_mul(n_patients),
        }
    }
}

impl fmt::Display for Horizon {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Horizon::Steps(s) => write!(f, "{s}"),
            Horizon::PerPatient(k) => write!(f, "{k}N"),
        }
    }
}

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
    /// The ward beyond the paper (`[ward]`, `[arrivals]`; docs/model.md
    /// §10, "Wards beyond the paper"): the paper's ward when both tables
    /// are absent.
    pub ward: Ward,
}

/// A value per resource: one for all, or a list with one per resource.
#[derive(Clone, Debug, PartialEq)]
pub enum PerResource {
    All(u32),
    List(Vec<u32>),
}

impl PerResource {
    /// The value of resource `r`.
    pub fn at(&self, r: usize) -> u32 {
        match self {
            PerResource::All(v) => *v,
            PerResource::List(list) => list.get(r).copied().unwrap_or(1),
        }
    }

    /// The values of `m` resources.
    pub fn of(&self, m: u32) -> Vec<u32> {
        (0..m as usize).map(|r| self.at(r)).collect()
    }

    fn is_one(&self) -> bool {
        match self {
            PerResource::All(v) => *v == 1,
            PerResource::List(list) => list.iter().all(|&v| v == 1),
        }
    }

    /// The largest value.
    pub fn max(&self) -> u32 {
        match self {
            PerResource::All(v) => *v,
            PerResource::List(list) => list.iter().copied().max().unwrap_or(1),
        }
    }
}

/// When patients arrive (`[arrivals]`).
#[derive(Clone, Debug, PartialEq, Default)]
pub enum Arrivals {
    /// Everybody at step 0 (the paper's model, docs/model.md §1.1).
    #[default]
    Together,
    /// Patient `i` at `steps[i]` (nondecreasing).
    Fixed(Vec<u32>),
    /// The first `N` arrivals of a Poisson process of a rate per step: the
    /// rates the scenario sweeps (`rate = 0.8` or `rate = [0.25, 0.8, 2]`),
    /// in file order, at least one and distinct. A sweep point's own rate
    /// is [`SweepPoint::rate`] ([`Ward::rate_of`]).
    Poisson(Vec<f64>),
}

/// The ward's resources and patients beyond the paper's (docs/model.md
/// §10): copies and durations of
/// resources, partial-order pathways, arrivals over time.
#[derive(Clone, Debug, PartialEq)]
pub struct Ward {
    pub copies: PerResource,
    pub durations: PerResource,
    /// Resource labels (`r0`, `r1`, ... when empty).
    pub names: Vec<String>,
    /// The chance that an earlier pathway position must precede a later
    /// one; 1 is the paper's chain (docs/model.md §10.2).
    pub precedence: f64,
    pub arrivals: Arrivals,
    /// The conditions the file names (`[[ward.condition]]`), in file order;
    /// empty: the `D` random conditions of docs/model.md §3.1.
    pub conditions: Vec<NamedCondition>,
}

/// A condition written in the scenario file (`[[ward.condition]]`,
/// docs/model.md "Named conditions"): its pathway by resource name, its
/// order, and optionally its criticality and its share of the patients.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedCondition {
    pub name: String,
    /// The resource ids in position order: the file's order when it is a
    /// linear extension of `after`, else the file's order sorted
    /// topologically (an earlier listed resource first among those free).
    pub pathway: Vec<u32>,
    /// `after[j]`: the positions (a bit set) that must precede position `j`
    /// (the file's `after`). Empty: a chain in `pathway` order, the
    /// paper's (docs/model.md §10.3).
    pub after: Vec<u64>,
    /// `c_d`; drawn as docs/model.md §3.1 draws it when `None`.
    pub criticality: Option<f64>,
    /// The weight of this condition in a patient's draw (every condition
    /// has one or none has; none: uniform, the paper's `phi_d = 1/D`,
    /// docs/model.md §3.2).
    pub share: Option<f64>,
}

impl Default for Ward {
    fn default() -> Ward {
        Ward {
            copies: PerResource::All(1),
            durations: PerResource::All(1),
            names: Vec::new(),
            precedence: 1.0,
            arrivals: Arrivals::Together,
            conditions: Vec::new(),
        }
    }
}

/// The upper bound on one patient's resource states that a scenario may
/// reach ([`agent::model::Space::bound`]): the card's own limit, so that a
/// scenario's patient always fits in a card.
pub const MAX_PATIENT_STATES: u128 = agent::card::MAX_CARD_STATES;

/// The latest arrival step a scenario may give (half of the longest run a
/// ward may describe, `protocol::ward::MAX_RUN_STEPS`).
pub const MAX_ARRIVAL_STEP: u32 = protocol::ward::MAX_RUN_STEPS / 2;

impl Ward {
    /// True for the paper's ward (docs/model.md §1.3): one copy and one
    /// step per resource, chains,
    /// everybody at step 0. Labels change nothing.
    pub fn is_spec(&self) -> bool {
        self.copies.is_one()
            && self.durations.is_one()
            && self.precedence >= 1.0
            && self.arrivals == Arrivals::Together
            && self.conditions.is_empty()
    }

    /// The table a feature comes from, for the refusals of what does not
    /// run it yet: `[arrivals]`, `[[ward.condition]]` or `[ward]`.
    pub fn feature(&self) -> Option<&'static str> {
        if self.arrivals != Arrivals::Together {
            Some("[arrivals]")
        } else if !self.conditions.is_empty() {
            Some("[[ward.condition]]")
        } else if !self.is_spec() {
            Some("[ward]")
        } else {
            None
        }
    }

    /// The Poisson rate of `point`'s arrivals: `None` unless the ward has
    /// Poisson arrivals; the point's own rate, or the first rate swept for
    /// a point that carries none (one made by [`SweepPoint::new`]).
    pub fn rate_of(&self, point: &SweepPoint) -> Option<f64> {
        match &self.arrivals {
            Arrivals::Poisson(rates) => point.rate.or_else(|| rates.first().copied()),
            Arrivals::Together | Arrivals::Fixed(_) => None,
        }
    }

    /// The Poisson rates swept (`[arrivals] rate`), in file order; empty
    /// without Poisson arrivals.
    pub fn rates(&self) -> &[f64] {
        match &self.arrivals {
            Arrivals::Poisson(rates) => rates,
            Arrivals::Together | Arrivals::Fixed(_) => &[],
        }
    }

    /// The label of resource `r`.
    pub fn name(&self, r: usize) -> String {
        self.names
            .get(r)
            .cloned()
            .unwrap_or_else(|| format!("r{r}"))
    }
}

/// One point of a scenario's sweep, with its horizon.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweepPoint {
    /// The sizes: every random stream's coordinates (`scenario::world::seed`). The
    /// belief mode and the arrival rate are not among them, so every mode
    /// and every rate of a point sees the same draws and the same health
    /// randomness (and, at each rate, the same arrival stream's uniforms:
    /// a rate scales the gaps between arrivals).
    pub point: Point,
    pub horizon: u32,
    pub beliefs: BeliefMode,
    /// The Poisson arrival rate (`[arrivals] rate`); `None` when the
    /// scenario has no Poisson arrivals (or the point was made without a
    /// scenario: the ward's first rate, [`Ward::rate_of`]).
    pub rate: Option<f64>,
}

impl SweepPoint {
    /// A point from explicit sizes, for populations built without a scenario
    /// file (tests, benchmarks, tools).
    pub fn new(
        patients: u32,
        resources: u32,
        conditions: u32,
        pathway_length: u32,
        horizon: u32,
    ) -> SweepPoint {
        SweepPoint {
            point: Point {
                patients,
                resources,
                conditions,
                pathway_length,
            },
            horizon,
            beliefs: BeliefMode::Paper,
            rate: None,
        }
    }

    /// The same point with another belief mode.
    pub fn with_beliefs(self, beliefs: BeliefMode) -> SweepPoint {
        SweepPoint { beliefs, ..self }
    }

    /// The same point with another Poisson arrival rate.
    pub fn with_rate(self, rate: Option<f64>) -> SweepPoint {
        SweepPoint { rate, ..self }
    }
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
        const KNOWN: [&str; 14] = [
            "name",
            "patients",
            "resources",
            "conditions",
            "pathway_length",
            "horizon",
            "draws",
            "trials",
            "mechanisms",
            "seed",
            "uct",
            "beliefs",
            "ward",
            "arrivals",
        ];
        for key in table.keys() {
            if !KNOWN.contains(&key.as_str()) {
                return Err(err(
                    key,
                    format!("unknown field (known fields: {})", KNOWN.join(", ")),
                ));
            }
        }
        let get = |field: &str| {
            table
                .get(field)
                .ok_or_else(|| err(field, "missing".to_string()))
        };

        let name = match table.get("name") {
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
        let patients = positive_list(get("patients")?).map_err(|m| err("patients", m))?;
        // Named conditions (`[[ward.condition]]`) fix the resources (the
        // names), the conditions and the pathway length (the longest
        // pathway): the three may then be left out, and are checked below.
        let named = named_resources(&table).map_err(|(f, m)| err(&f, m))?;
        let resources = match (table.get("resources"), named) {
            (None, Some(m)) => vec![m],
            _ => positive_list(get("resources")?).map_err(|m| err("resources", m))?,
        };
        let conditions = match (table.get("conditions"), named) {
            (None, Some(_)) => None,
            _ => Some(positive(get("conditions")?).map_err(|m| err("conditions", m))?),
        };
        let pathway_length = match (table.get("pathway_length"), named) {
            (None, Some(_)) => Vec::new(),
            _ => positive_list(get("pathway_length")?).map_err(|m| err("pathway_length", m))?,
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
        let horizon = horizon(get("horizon")?).map_err(|m| err("horizon", m))?;
        let draws = positive(get("draws")?).map_err(|m| err("draws", m))?;
        let trials = positive(get("trials")?).map_err(|m| err("trials", m))?;
        let mechanisms = mechanisms(get("mechanisms")?).map_err(|m| err("mechanisms", m))?;
        let seed = match get("seed")? {
            toml::Value::Integer(i) if *i >= 0 => *i as u64,
            v => {
                return Err(err(
                    "seed",
                    format!("expected a non-negative integer, found {}", show(v)),
                ))
            }
        };
        let uct = match table.get("uct") {
            None => UctConfig::default(),
            Some(toml::Value::Table(t)) => uct(t).map_err(|(f, m)| err(&format!("uct.{f}"), m))?,
            Some(v) => return Err(err("uct", format!("expected a table, found {}", show(v)))),
        };
        let beliefs = match table.get("beliefs") {
            None => vec![BeliefMode::Paper],
            Some(v) => belief_list(v).map_err(|m| err("beliefs", m))?,
        };
        if mechanisms.contains(&Method::Uct) {
            for &n in &patients {
                check_patients(n).map_err(|m| err("patients", m))?;
            }
        }
        let ward =
            ward(&table, &resources, &patients, &pathway_length).map_err(|(f, m)| err(&f, m))?;
        let (conditions, pathway_length) = if ward.conditions.is_empty() {
            (conditions.unwrap_or_default(), pathway_length)
        } else {
            named_sizes(&ward, &resources, conditions, &pathway_length)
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
            ward,
        })
    }
}

/// The number of resources `[ward] names` gives when the file names its
/// conditions (`[[ward.condition]]`), `None` when it does not.
fn named_resources(table: &toml::Table) -> Result<Option<u32>, (String, String)> {
    let Some(toml::Value::Table(ward)) = table.get("ward") else {
        return Ok(None);
    };
    if !ward.contains_key("condition") {
        return Ok(None);
    }
    match ward.get("names") {
        Some(toml::Value::Array(names)) if !names.is_empty() => Ok(Some(names.len() as u32)),
        Some(v) => Err((
            "ward.names".into(),
            format!(
                "expected a non-empty list of resource names, found {}",
                show(v)
            ),
        )),
        None => Err((
            "ward.names".into(),
            "missing: [[ward.condition]] writes its pathways by these names".into(),
        )),
    }
}

/// With named conditions: `conditions` and `pathway_length` are theirs (the
/// number of conditions, the longest pathway), and a value the file gives
/// for them or for `resources` must be that one (they are not sweep axes).
fn named_sizes(
    ward: &Ward,
    resources: &[u32],
    conditions: Option<u32>,
    pathway_length: &[u32],
) -> Result<(u32, Vec<u32>), (&'static str, String)> {
    let n_names = ward.names.len();
    if resources.len() != 1 {
        return Err((
            "resources",
            format!("{resources:?}: [[ward.condition]] fixes it to the {n_names} resources of [ward] names; give one value or leave it out"),
        ));
    }
    let count = ward.conditions.len() as u32;
    if let Some(d) = conditions.filter(|&d| d != count) {
        return Err((
            "conditions",
            format!("{d}, but [[ward.condition]] names {count} conditions; give {count} or leave it out"),
        ));
    }
    let longest = ward
        .conditions
        .iter()
        .map(|c| c.pathway.len() as u32)
        .max()
        .unwrap_or(1);
    if !pathway_length.is_empty() && pathway_length != [longest] {
        return Err((
            "pathway_length",
            format!("{pathway_length:?}: [[ward.condition]] fixes it to its longest pathway, {longest}; give {longest} or leave it out"),
        ));
    }
    Ok((count, vec![longest]))
}

/// `[ward]` and `[arrivals]`, checked against the sweep: a list per
/// resource must match every `resources`, fixed arrivals must cover every
/// `patients`, and the patients' state spaces must fit.
fn ward(
    table: &toml::Table,
    resources: &[u32],
    patients: &[u32],
    pathway_length: &[u32],
) -> Result<Ward, (String, String)> {
    let mut ward = Ward::default();
    let field = |t: &str, k: &str| format!("{t}.{k}");
    if let Some(v) = table.get("ward") {
        let toml::Value::Table(t) = v else {
            return Err((
                "ward".into(),
                format!("expected a table, found {}", show(v)),
            ));
        };
        const KNOWN: [&str; 5] = ["copies", "durations", "names", "precedence", "condition"];
        for key in t.keys() {
            if !KNOWN.contains(&key.as_str()) {
                return Err((
                    field("ward", key),
                    format!("unknown field (known fields: {})", KNOWN.join(", ")),
                ));
            }
        }
        let per_resource = |key: &str| -> Result<Option<PerResource>, (String, String)> {
            let Some(v) = t.get(key) else { return Ok(None) };
            let f = field("ward", key);
            let value = match v {
                toml::Value::Array(items) => PerResource::List(
                    items
                        .iter()
                        .enumerate()
                        .map(|(i, item)| {
                            positive(item).map_err(|m| (f.clone(), format!("entry {i}: {m}")))
                        })
                        .collect::<Result<_, _>>()?,
                ),
                v => PerResource::All(positive(v).map_err(|m| (f.clone(), m))?),
            };
            if let PerResource::List(list) = &value {
                if let Some(&m) = resources.iter().find(|&&m| m as usize != list.len()) {
                    return Err((
                        f,
                        format!("{} entries, but resources = {m}: one per resource, or one value for all", list.len()),
                    ));
                }
            }
            Ok(Some(value))
        };
        if let Some(c) = per_resource("copies")? {
            ward.copies = c;
        }
        if let Some(d) = per_resource("durations")? {
            if d.max() > u32::from(u16::MAX) {
                return Err((
                    field("ward", "durations"),
                    format!("{} steps is more than the most, {}", d.max(), u16::MAX),
                ));
            }
            ward.durations = d;
        }
        if let Some(v) = t.get("names") {
            let f = field("ward", "names");
            let toml::Value::Array(items) = v else {
                return Err((f, format!("expected a list of strings, found {}", show(v))));
            };
            let names = items
                .iter()
                .enumerate()
                .map(|(i, item)| match item {
                    toml::Value::String(s) if !s.trim().is_empty() => Ok(s.clone()),
                    v => Err((
                        f.clone(),
                        format!("entry {i}: expected a non-empty string, found {}", show(v)),
                    )),
                })
                .collect::<Result<Vec<_>, _>>()?;
            if let Some(&m) = resources.iter().find(|&&m| m as usize != names.len()) {
                return Err((f, format!("{} names, but resources = {m}", names.len())));
            }
            if let Some(dup) = names
                .iter()
                .enumerate()
                .find_map(|(i, n)| names[..i].contains(n).then_some(n))
            {
                return Err((f, format!("\"{dup}\" is listed twice")));
            }
            ward.names = names;
        }
        if let Some(v) = t.get("precedence") {
            let f = field("ward", "precedence");
            let q = match v {
                toml::Value::Float(x) => *x,
                toml::Value::Integer(i) => *i as f64,
                v => {
                    return Err((
                        f,
                        format!("expected a probability in [0, 1], found {}", show(v)),
                    ))
                }
            };
            if !(0.0..=1.0).contains(&q) {
                return Err((f, format!("expected a probability in [0, 1], found {q}")));
            }
            ward.precedence = q;
        }
        if let Some(v) = t.get("condition") {
            if t.contains_key("precedence") {
                return Err((
                    field("ward", "precedence"),
                    "give either precedence or [[ward.condition]] (whose `after` orders each pathway), not both".into(),
                ));
            }
            ward.conditions = named_conditions(v, &ward.names, &ward.durations)?;
        }
    }
    if let Some(v) = table.get("arrivals") {
        let toml::Value::Table(t) = v else {
            return Err((
                "arrivals".into(),
                format!("expected a table, found {}", show(v)),
            ));
        };
        const KNOWN: [&str; 2] = ["steps", "rate"];
        for key in t.keys() {
            if !KNOWN.contains(&key.as_str()) {
                return Err((
                    field("arrivals", key),
                    format!("unknown field (known fields: {})", KNOWN.join(", ")),
                ));
            }
        }
        ward.arrivals = match (t.get("steps"), t.get("rate")) {
            (Some(steps), Some(rate)) => {
                return Err((
                    "arrivals".into(),
                    format!(
                    "give either steps or rate, not both: found steps = {steps} and rate = {rate}"
                ),
                ))
            }
            (None, None) => {
                return Err((
                    "arrivals".into(),
                    "expected steps = [..] or rate = R".into(),
                ))
            }
            (Some(v), None) => {
                let f = field("arrivals", "steps");
                let toml::Value::Array(items) = v else {
                    return Err((f, format!("expected a list of steps, found {}", show(v))));
                };
                let steps = items
                    .iter()
                    .enumerate()
                    .map(|(i, item)| match item {
                        toml::Value::Integer(x) if *x >= 0 && *x <= i64::from(u32::MAX) => {
                            Ok(*x as u32)
                        }
                        v => Err((
                            f.clone(),
                            format!(
                                "entry {i}: expected a step (an integer >= 0), found {}",
                                show(v)
                            ),
                        )),
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                if let Some((i, x)) = steps
                    .iter()
                    .enumerate()
                    .find(|(_, &x)| x > MAX_ARRIVAL_STEP)
                {
                    return Err((
                        f,
                        format!("entry {i} ({x}) is after step {MAX_ARRIVAL_STEP}: a run (the last arrival plus the horizon) lasts at most {} steps", protocol::ward::MAX_RUN_STEPS),
                    ));
                }
                if let Some(i) = (1..steps.len()).find(|&i| steps[i] < steps[i - 1]) {
                    return Err((
                        f,
                        format!("entry {i} ({}) is before entry {} ({}): a patient's index is its arrival order, so steps must not decrease", steps[i], i - 1, steps[i - 1]),
                    ));
                }
                if let Some(&n) = patients.iter().find(|&&n| n as usize > steps.len()) {
                    return Err((
                        f,
                        format!(
                            "{} steps, but patients = {n}: one step per patient",
                            steps.len()
                        ),
                    ));
                }
                Arrivals::Fixed(steps)
            }
            (None, Some(v)) => {
                let most = patients.iter().copied().max().unwrap_or(1);
                Arrivals::Poisson(rate_list(v, most).map_err(|m| (field("arrivals", "rate"), m))?)
            }
        };
    }
    if ward.conditions.is_empty() && (ward.precedence < 1.0 || !ward.durations.is_one()) {
        for &k in pathway_length {
            let bound = agent::model::Space::bound(k, ward.durations.max(), false);
            if bound > MAX_PATIENT_STATES {
                return Err((
                    "pathway_length".into(),
                    format!("{k} with [ward] precedence or durations gives up to {bound} resource states per patient, more than the most, {MAX_PATIENT_STATES}"),
                ));
            }
        }
    }
    Ok(ward)
}

/// The longest pathway a patient's resource state can hold: one bit per
/// position in a `u64` (`agent::model::ResourceState`).
pub const MAX_PATHWAY: usize = 64;

/// `[[ward.condition]]`: each entry's `name`, `pathway` (resource names of
/// `[ward] names`, distinct), optional `after = { resource = [resources
/// that must precede it] }`, `criticality` in `[1, 2]` and `share`.
fn named_conditions(
    v: &toml::Value,
    names: &[String],
    durations: &PerResource,
) -> Result<Vec<NamedCondition>, (String, String)> {
    let toml::Value::Array(items) = v else {
        return Err((
            "ward.condition".into(),
            format!("expected [[ward.condition]] tables, found {}", show(v)),
        ));
    };
    if items.is_empty() {
        return Err((
            "ward.condition".into(),
            "expected at least one condition, found an empty list".into(),
        ));
    }
    let mut out: Vec<NamedCondition> = Vec::new();
    for (i, item) in items.iter().enumerate() {
        let at = |key: &str| format!("ward.condition[{i}].{key}");
        let toml::Value::Table(t) = item else {
            return Err((
                format!("ward.condition[{i}]"),
                format!("expected a table, found {}", show(item)),
            ));
        };
        const KNOWN: [&str; 5] = ["name", "pathway", "after", "criticality", "share"];
        if let Some(key) = t.keys().find(|k| !KNOWN.contains(&k.as_str())) {
            return Err((
                at(key),
                format!("unknown field (known fields: {})", KNOWN.join(", ")),
            ));
        }
        let name = match t.get("name") {
            Some(toml::Value::String(s)) if !s.trim().is_empty() => s.clone(),
            Some(v) => {
                return Err((
                    at("name"),
                    format!("expected a non-empty string, found {}", show(v)),
                ))
            }
            None => return Err((at("name"), "missing".into())),
        };
        if let Some(j) = out.iter().position(|c| c.name == name) {
            return Err((
                at("name"),
                format!("\"{name}\" is the name of condition {j} too"),
            ));
        }
        // Resource names to ids, for `pathway` and `after`.
        let resource = |key: String, entry: &toml::Value| -> Result<u32, (String, String)> {
            match entry {
                toml::Value::String(s) => names
                    .iter()
                    .position(|n| n == s)
                    .map(|r| r as u32)
                    .ok_or_else(|| {
                        (
                            key.clone(),
                            format!(
                            "condition \"{name}\": \"{s}\" is not a resource of [ward] names ({})",
                            names.join(", ")
                        ),
                        )
                    }),
                v => Err((
                    key.clone(),
                    format!(
                        "condition \"{name}\": expected a resource name, found {}",
                        show(v)
                    ),
                )),
            }
        };
        let listed: Vec<u32> = match t.get("pathway") {
            Some(toml::Value::Array(entries)) if !entries.is_empty() => entries
                .iter()
                .map(|e| resource(at("pathway"), e))
                .collect::<Result<_, _>>()?,
            Some(v) => {
                return Err((
                    at("pathway"),
                    format!(
                    "condition \"{name}\": expected a non-empty list of resource names, found {}",
                    show(v)
                ),
                ))
            }
            None => return Err((at("pathway"), "missing".into())),
        };
        if let Some(j) = (1..listed.len()).find(|&j| listed[..j].contains(&listed[j])) {
            return Err((
                at("pathway"),
                format!(
                    "condition \"{name}\": \"{}\" is listed twice: a pathway holds distinct resources",
                    names[listed[j] as usize]
                ),
            ));
        }
        if listed.len() > MAX_PATHWAY {
            return Err((
                at("pathway"),
                format!(
                    "condition \"{name}\": {} resources, more than the most, {MAX_PATHWAY}",
                    listed.len()
                ),
            ));
        }
        // `before[p]`: the listed positions that must precede listed
        // position `p`.
        let before: Option<Vec<u64>> = match t.get("after") {
            None => None,
            Some(toml::Value::Table(edges)) => {
                let mut before = vec![0u64; listed.len()];
                let on_pathway = |key: String, r: u32| -> Result<usize, (String, String)> {
                    listed.iter().position(|&x| x == r).ok_or_else(|| {
                        (
                            key,
                            format!(
                                "condition \"{name}\": \"{}\" is not on its pathway",
                                names[r as usize]
                            ),
                        )
                    })
                };
                for (later, earlier) in edges {
                    let j = on_pathway(at("after"), resource(at("after"), &toml::Value::String(later.clone()))?)?;
                    let toml::Value::Array(earlier) = earlier else {
                        return Err((
                            at("after"),
                            format!(
                                "condition \"{name}\": {later} = expected a list of resource names, found {}",
                                show(earlier)
                            ),
                        ));
                    };
                    for e in earlier {
                        let p = on_pathway(at("after"), resource(at("after"), e)?)?;
                        if p == j {
                            return Err((
                                at("after"),
                                format!("condition \"{name}\": \"{later}\" after itself"),
                            ));
                        }
                        before[j] |= 1 << p;
                    }
                }
                Some(before)
            }
            Some(v) => {
                return Err((
                    at("after"),
                    format!(
                        "condition \"{name}\": expected a table such as {{ ct = [\"triage\"] }}, found {}",
                        show(v)
                    ),
                ))
            }
        };
        let (pathway, after) = match &before {
            None => (listed.clone(), Vec::new()),
            Some(before) => {
                let order = linear_extension(before).map_err(|cycle| {
                    let path: Vec<&str> = cycle
                        .iter()
                        .map(|&p| names[listed[p] as usize].as_str())
                        .collect();
                    (
                        at("after"),
                        format!("condition \"{name}\": a cycle: {}", path.join(" -> ")),
                    )
                })?;
                let mut at_position = vec![0usize; listed.len()];
                for (j, &p) in order.iter().enumerate() {
                    at_position[p] = j;
                }
                let after = order
                    .iter()
                    .map(|&p| {
                        agent::model::positions(before[p])
                            .fold(0u64, |set, q| set | 1 << at_position[q as usize])
                    })
                    .collect();
                (order.iter().map(|&p| listed[p]).collect(), after)
            }
        };
        let number = |key: &str| -> Result<Option<f64>, (String, String)> {
            match t.get(key) {
                None => Ok(None),
                Some(toml::Value::Float(x)) => Ok(Some(*x)),
                Some(toml::Value::Integer(x)) => Ok(Some(*x as f64)),
                Some(v) => Err((
                    at(key),
                    format!("condition \"{name}\": expected a number, found {}", show(v)),
                )),
            }
        };
        let criticality = number("criticality")?;
        if let Some(c) = criticality.filter(|c| !(1.0..=2.0).contains(c)) {
            return Err((
                at("criticality"),
                format!("condition \"{name}\": expected a criticality in [1, 2] (the paper's range), found {c}"),
            ));
        }
        let share = number("share")?;
        if let Some(w) = share.filter(|w| !(w.is_finite() && *w > 0.0)) {
            return Err((
                at("share"),
                format!("condition \"{name}\": expected a positive number, found {w}"),
            ));
        }
        if let Some(first) = out.first() {
            if first.share.is_some() != share.is_some() {
                let (with, without) = if share.is_some() {
                    (&name, &first.name)
                } else {
                    (&first.name, &name)
                };
                return Err((
                    at("share"),
                    format!("give a share to every condition or to none: \"{with}\" has one and \"{without}\" has none"),
                ));
            }
        }
        let spec = after.is_empty() && pathway.iter().all(|&r| durations.at(r as usize) == 1);
        let longest = pathway
            .iter()
            .map(|&r| durations.at(r as usize))
            .max()
            .unwrap_or(1);
        let bound = agent::model::Space::bound(pathway.len() as u32, longest, spec);
        if bound > MAX_PATIENT_STATES {
            return Err((
                at("pathway"),
                format!("condition \"{name}\": {} resources give up to {bound} resource states per patient, more than the most, {MAX_PATIENT_STATES}", pathway.len()),
            ));
        }
        out.push(NamedCondition {
            name,
            pathway,
            after,
            criticality,
            share,
        });
    }
    Ok(out)
}

/// The positions `0..n` in an order where each comes after every position
/// of `before[p]` (Kahn's algorithm, the smallest free position first, so
/// that an order that already is one is kept); or a cycle, as positions
/// each of which must precede the next, the last being the first.
fn linear_extension(before: &[u64]) -> Result<Vec<usize>, Vec<usize>> {
    let n = before.len();
    let mut order = Vec::with_capacity(n);
    let mut placed = 0u64;
    while order.len() < n {
        let free = (0..n).find(|&p| placed & (1 << p) == 0 && before[p] & !placed == 0);
        match free {
            Some(p) => {
                order.push(p);
                placed |= 1 << p;
            }
            None => {
                // Every unplaced position has an unplaced predecessor: walk
                // predecessors until one repeats.
                let mut walk = vec![(0..n).find(|&p| placed & (1 << p) == 0).unwrap_or(0)];
                loop {
                    let last = walk[walk.len() - 1];
                    let pred = agent::model::positions(before[last] & !placed)
                        .next()
                        .unwrap_or(0) as usize;
                    if let Some(start) = walk.iter().position(|&p| p == pred) {
                        let mut cycle: Vec<usize> = walk[start..].iter().rev().copied().collect();
                        cycle.push(cycle[0]);
                        return Err(cycle);
                    }
                    walk.push(pred);
                }
            }
        }
    }
    Ok(order)
}

/// `[arrivals] rate`: one rate, or a non-empty list of distinct rates (a
/// sweep axis), each checked by [`check_rate`] against the most patients
/// of the sweep.
fn rate_list(v: &toml::Value, most: u32) -> Result<Vec<f64>, String> {
    const EXPECTED: &str = "expected a positive number of patients per step";
    let one = |v: &toml::Value| -> Result<f64, String> {
        let rate = match v {
            toml::Value::Float(x) => *x,
            toml::Value::Integer(i) => *i as f64,
            v => return Err(format!("{EXPECTED}, found {}", show(v))),
        };
        check_rate(rate, most)?;
        Ok(rate)
    };
    let rates = match v {
        toml::Value::Array(items) if items.is_empty() => {
            return Err(format!(
                "{EXPECTED} or a non-empty list of them, found an empty list"
            ))
        }
        toml::Value::Array(items) => items
            .iter()
            .enumerate()
            .map(|(i, item)| one(item).map_err(|m| format!("entry {i}: {m}")))
            .collect::<Result<Vec<_>, _>>()?,
        v => vec![one(v)?],
    };
    if let Some((i, dup)) = rates
        .iter()
        .enumerate()
        .find(|&(i, r)| rates[..i].contains(r))
    {
        return Err(format!(
            "entry {i}: {dup} is listed twice: each rate is a sweep point of its own"
        ));
    }
    Ok(rates)
}

/// Checks one Poisson arrival rate for a population of up to `patients`:
/// a finite positive number of patients per step whose arrivals spread
/// over at most [`MAX_ARRIVAL_STEP`] steps (`(N - 1) / rate`, their
/// expected span). The message names the value.
pub fn check_rate(rate: f64, patients: u32) -> Result<(), String> {
    if !(rate.is_finite() && rate > 0.0) {
        return Err(format!(
            "expected a positive number of patients per step, found {rate}"
        ));
    }
    let span = f64::from(patients.saturating_sub(1)) / rate;
    if span > f64::from(MAX_ARRIVAL_STEP) {
        return Err(format!("{rate} patients per step: {patients} patients would arrive over about {span:.0} steps, more than {MAX_ARRIVAL_STEP} (a run lasts at most {} steps)", protocol::ward::MAX_RUN_STEPS));
    }
    Ok(())
}

/// `beliefs`: one mode's name, or a non-empty list of distinct names.
fn belief_list(v: &toml::Value) -> Result<Vec<BeliefMode>, String> {
    let one = |v: &toml::Value| match v {
        toml::Value::String(s) => s.parse::<BeliefMode>(),
        v => Err(format!(
            "expected a belief mode's name (paper, learned, calibrated), found {}",
            show(v)
        )),
    };
    let list = match v {
        toml::Value::Array(items) if items.is_empty() => {
            return Err("expected at least one belief mode, found []".into())
        }
        toml::Value::Array(items) => items.iter().map(one).collect::<Result<Vec<_>, _>>()?,
        v => vec![one(v)?],
    };
    if let Some(dup) = list
        .iter()
        .enumerate()
        .find_map(|(i, m)| list[..i].contains(m).then_some(m))
    {
        return Err(format!("\"{dup}\" is listed twice"));
    }
    Ok(list)
}

/// How much search one decision gets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Budget {
    /// A fixed number of rollouts (iterations): deterministic.
    Rollouts(u64),
    /// Wall-clock milliseconds: as many rollouts as fit.
    Millis(u64),
}

/// UCT's settings (the scenario file's `[uct]` table).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UctConfig {
    pub budget: Budget,
    /// The UCB1 exploration constant `c`, in units of the spread of returns.
    pub exploration: f64,
    /// Independent trees searched in parallel (root parallelism).
    pub threads: u32,
    /// Run UCT on only the first this-many trials of each draw (the paper ran
    /// 10 UCT trials against 100 for the auctions); `None`: all of them.
    pub trials: Option<u32>,
}

impl Default for UctConfig {
    fn default() -> UctConfig {
        UctConfig {
            budget: Budget::Rollouts(1000),
            exploration: 1.0,
            threads: 1,
            trials: None,
        }
    }
}

/// The most patients a tree can key (two bits of health each in a `u128`).
pub const MAX_PATIENTS: usize = 64;

/// Refuses populations UCT cannot key: more than [`MAX_PATIENTS`].
pub fn check_patients(patients: u32) -> Result<(), String> {
    if patients as usize > MAX_PATIENTS {
        Err(format!(
            "{patients} patients: uct supports at most {MAX_PATIENTS}"
        ))
    } else {
        Ok(())
    }
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// A value as the user wrote it, for error messages.
fn show(v: &toml::Value) -> String {
    let kind = match v {
        toml::Value::String(_) => "string",
        toml::Value::Integer(_) => "integer",
        toml::Value::Float(_) => "float",
        toml::Value::Boolean(_) => "boolean",
        toml::Value::Datetime(_) => "datetime",
        toml::Value::Array(_) => "array",
        toml::Value::Table(_) => "table",
    };
    let text = match v {
        toml::Value::Table(_) => "{...}".to_string(),
        other => other.to_string(),
    };
    format!("{kind} {text}")
}

fn positive(v: &toml::Value) -> Result<u32, String> {
    match v {
        toml::Value::Integer(i) if *i >= 1 && *i <= i64::from(u32::MAX) => Ok(*i as u32),
        v => Err(format!("expected a positive integer, found {}", show(v))),
    }
}

fn positive_list(v: &toml::Value) -> Result<Vec<u32>, String> {
    match v {
        toml::Value::Array(items) => {
            if items.is_empty() {
                return Err(
                    "expected a positive integer or a non-empty list of them, found an empty list"
                        .to_string(),
                );
            }
            items
                .iter()
                .enumerate()
                .map(|(i, item)| positive(item).map_err(|m| format!("entry {i}: {m}")))
                .collect()
        }
        v => positive(v).map(|n| vec![n]).map_err(|_| {
            format!(
                "expected a positive integer or a list of them, found {}",
                show(v)
            )
        }),
    }
}

fn horizon(v: &toml::Value) -> Result<Horizon, String> {
    match v {
        toml::Value::Integer(_) => positive(v).map(Horizon::Steps),
        toml::Value::String(s) => {
            let t = s.trim();
            let factor = t.strip_suffix('N').map(|f| f.trim()).map(|f| {
                if f.is_empty() {
                    Ok(1)
                } else {
                    f.parse::<u32>()
                }
            });
            match factor {
                Some(Ok(k)) if k >= 1 => Ok(Horizon::PerPatient(k)),
                _ => Err(format!(
                    "expected a positive integer or a positive multiple of N such as \"10N\", found {}",
                    show(v)
                )),
            }
        }
        v => Err(format!(
            "expected a positive integer or a multiple of N such as \"10N\", found {}",
            show(v)
        )),
    }
}

fn uct(table: &toml::Table) -> Result<UctConfig, (String, String)> {
    const KNOWN: [&str; 5] = [
        "rollouts",
        "milliseconds",
        "exploration",
        "threads",
        "trials",
    ];
    for key in table.keys() {
        if !KNOWN.contains(&key.as_str()) {
            return Err((
                key.clone(),
                format!("unknown field (known fields: {})", KNOWN.join(", ")),
            ));
        }
    }
    let mut config = UctConfig::default();
    let count = |key: &str| -> Result<Option<u64>, (String, String)> {
        match table.get(key) {
            None => Ok(None),
            Some(toml::Value::Integer(i)) if *i >= 1 => Ok(Some(*i as u64)),
            Some(v) => Err((
                key.to_string(),
                format!("expected a positive integer, found {}", show(v)),
            )),
        }
    };
    config.budget = match (count("rollouts")?, count("milliseconds")?) {
        (Some(_), Some(_)) => {
            return Err((
                "milliseconds".into(),
                "give either `rollouts` or `milliseconds`, not both".into(),
            ))
        }
        (Some(n), None) => Budget::Rollouts(n),
        (None, Some(ms)) => Budget::Millis(ms),
        (None, None) => config.budget,
    };
    match table.get("exploration") {
        None => {}
        Some(toml::Value::Float(f)) if f.is_finite() && *f >= 0.0 => config.exploration = *f,
        Some(toml::Value::Integer(i)) if *i >= 0 => config.exploration = *i as f64,
        Some(v) => {
            return Err((
                "exploration".into(),
                format!("expected a non-negative number, found {}", show(v)),
            ))
        }
    }
    if let Some(t) = count("trials")? {
        config.trials = Some(
            u32::try_from(t).map_err(|_| ("trials".to_string(), format!("{t} is too large")))?,
        );
    }
    if let Some(t) = count("threads")? {
        config.threads =
            u32::try_from(t).map_err(|_| ("threads".to_string(), format!("{t} is too large")))?;
    }
    Ok(config)
}

fn mechanisms(v: &toml::Value) -> Result<Vec<Method>, String> {
    let toml::Value::Array(items) = v else {
        return Err(format!(
            "expected a list of mechanism names, found {}",
            show(v)
        ));
    };
    if items.is_empty() {
        return Err("expected at least one mechanism, found an empty list".to_string());
    }
    let mut out: Vec<Method> = Vec::new();
    for (i, item) in items.iter().enumerate() {
        let toml::Value::String(name) = item else {
            return Err(format!(
                "entry {i}: expected a mechanism name, found {}",
                show(item)
            ));
        };
        let method = Method::from_name(name).ok_or_else(|| {
            format!(
                "entry {i}: unknown mechanism \"{name}\" (known: {})",
                Method::names().join(", ")
            )
        })?;
        if out.contains(&method) {
            return Err(format!("entry {i}: mechanism \"{name}\" is listed twice"));
        }
        out.push(method);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
name = "t"
patients = [2, 3]
resources = 4
conditions = 4
pathway_length = 4
horizon = "10N"
draws = 2
trials = 3
mechanisms = ["regret-iterative", "fcfs"]
seed = 7
"#;

    fn parse(text: &str) -> Result<Scenario, String> {
        Scenario::parse(text, Path::new("s.toml")).map_err(|e| e.to_string())
    }

    #[test]
    fn a_good_file_parses() {
        let s = parse(GOOD).expect("valid");
        assert_eq!(s.patients, vec![2, 3]);
        assert_eq!(s.horizon, Horizon::PerPatient(10));
        assert_eq!(s.points().len(), 2);
        assert_eq!(s.points()[1].horizon, 30);
        assert_eq!(s.uct, UctConfig::default());
        let s = parse(&format!(
            "{GOOD}\n[uct]\nmilliseconds = 250\nexploration = 2\nthreads = 2"
        ))
        .expect("valid");
        assert_eq!(
            s.uct,
            UctConfig {
                budget: Budget::Millis(250),
                exploration: 2.0,
                threads: 2,
                trials: None,
            }
        );
    }

    #[test]
    fn belief_modes_sweep_innermost_and_default_to_the_papers() {
        assert_eq!(parse(GOOD).expect("valid").beliefs, vec![BeliefMode::Paper]);
        let s = parse(&format!("beliefs = [\"paper\", \"calibrated\"]\n{GOOD}")).expect("valid");
        let points = s.points();
        assert_eq!(points.len(), 4);
        assert_eq!(points[0].beliefs, BeliefMode::Paper);
        assert_eq!(points[1].beliefs, BeliefMode::Calibrated);
        // Modes share their sizes: the same streams.
        assert_eq!(points[0].point, points[1].point);
        let s = parse(&format!("beliefs = \"learned\"\n{GOOD}")).expect("valid");
        assert_eq!(s.beliefs, vec![BeliefMode::Learned]);
        let cases: &[(&str, &[&str])] = &[
            (
                "beliefs = \"guessed\"",
                &["`beliefs`", "\"guessed\"", "paper, learned, calibrated"],
            ),
            ("beliefs = []", &["`beliefs`", "at least one"]),
            ("beliefs = [\"paper\", \"paper\"]", &["`beliefs`", "twice"]),
            ("beliefs = 3", &["`beliefs`", "integer 3"]),
        ];
        for (line, words) in cases {
            let msg = parse(&format!("{line}\n{GOOD}")).expect_err(line);
            for w in *words {
                assert!(msg.contains(w), "{line}: {msg} lacks {w}");
            }
        }
    }

    #[test]
    fn a_ward_beyond_the_papers_parses_and_defaults_to_specs() {
        let s = parse(GOOD).expect("valid");
        assert!(s.ward.is_spec());
        assert_eq!(s.ward.feature(), None);
        let s = parse(&format!(
            "{GOOD}\n[ward]\ncopies = [2, 1, 1, 3]\ndurations = 2\nnames = [\"a\", \"b\", \"c\", \"d\"]\nprecedence = 0.5\n[arrivals]\nsteps = [0, 1, 1, 4]\n"
        ))
        .expect("valid");
        assert_eq!(s.ward.copies.of(4), vec![2, 1, 1, 3]);
        assert_eq!(s.ward.durations.of(4), vec![2; 4]);
        assert_eq!(s.ward.name(3), "d");
        assert_eq!(s.ward.precedence, 0.5);
        assert_eq!(s.ward.arrivals, Arrivals::Fixed(vec![0, 1, 1, 4]));
        assert_eq!(s.ward.feature(), Some("[arrivals]"));
        let s = parse(&format!("{GOOD}\n[arrivals]\nrate = 0.25\n")).expect("valid");
        assert_eq!(s.ward.arrivals, Arrivals::Poisson(vec![0.25]));
        // Only labels: still the paper's ward (docs/model.md §1.3).
        let s = parse(&format!(
            "{GOOD}\n[ward]\nnames = [\"a\", \"b\", \"c\", \"d\"]\ncopies = 1\n"
        ))
        .expect("valid");
        assert!(s.ward.is_spec());
    }

    /// `[arrivals] rate` sweeps: the outermost axis, each rate's points in
    /// its own file's order, and no stream coordinate.
    #[test]
    fn a_swept_rate_is_the_outermost_axis_and_no_stream_coordinate() {
        let sweep = parse(&format!("{GOOD}\n[arrivals]\nrate = [2, 0.25]\n")).expect("valid");
        assert_eq!(sweep.ward.arrivals, Arrivals::Poisson(vec![2.0, 0.25]));
        assert_eq!(sweep.ward.rates(), &[2.0, 0.25]);
        let points = sweep.points();
        let rates: Vec<Option<f64>> = points.iter().map(|p| p.rate).collect();
        assert_eq!(rates, [Some(2.0), Some(2.0), Some(0.25), Some(0.25)]);
        for rate in [2.0, 0.25] {
            let single = parse(&format!("{GOOD}\n[arrivals]\nrate = {rate:?}\n")).expect("valid");
            let own: Vec<SweepPoint> = points
                .iter()
                .copied()
                .filter(|p| p.rate == Some(rate))
                .collect();
            assert_eq!(own, single.points(), "rate {rate}");
            assert_eq!(single.point(3, 4, 4).rate, Some(rate));
        }
        // The same sizes at both rates: the same streams.
        assert_eq!(points[0].point, points[2].point);
        assert_eq!(points[1].point, points[3].point);
        // One value and a list of one are the same file.
        assert_eq!(
            parse(&format!("{GOOD}\n[arrivals]\nrate = 0.8\n")),
            parse(&format!("{GOOD}\n[arrivals]\nrate = [0.8]\n"))
        );
        // Without Poisson arrivals no point has a rate.
        let plain = parse(GOOD).expect("valid");
        assert!(plain.points().iter().all(|p| p.rate.is_none()));
        assert_eq!(plain.ward.rate_of(&plain.points()[0]), None);
        let fixed = parse(&format!("{GOOD}\n[arrivals]\nsteps = [0, 1, 2]\n")).expect("valid");
        assert!(fixed.points().iter().all(|p| p.rate.is_none()));
        // A point made without a scenario takes the ward's first rate.
        assert_eq!(
            sweep.ward.rate_of(&SweepPoint::new(2, 4, 4, 4, 20)),
            Some(2.0)
        );
    }

    #[test]
    fn bad_wards_name_the_field_and_the_value() {
        // (the tables' text, words the one-line error must hold)
        let cases: &[(&str, &[&str])] = &[
            (
                "[ward]\nbeds = 3",
                &[
                    "`ward.beds`",
                    "unknown field",
                    "copies, durations, names, precedence",
                ],
            ),
            (
                "[ward]\ncopies = 0",
                &["`ward.copies`", "positive integer", "integer 0"],
            ),
            (
                "[ward]\ncopies = [1, 0, 1, 1]",
                &["`ward.copies`", "entry 1", "integer 0"],
            ),
            (
                "[ward]\ncopies = [1, 2]",
                &["`ward.copies`", "2 entries", "resources = 4"],
            ),
            (
                "[ward]\ndurations = -1",
                &["`ward.durations`", "integer -1"],
            ),
            (
                "[ward]\ndurations = 70000",
                &["`ward.durations`", "70000 steps", "65535"],
            ),
            (
                "[ward]\nnames = [\"a\", \"a\", \"b\", \"c\"]",
                &["`ward.names`", "\"a\"", "twice"],
            ),
            (
                "[ward]\nnames = [\"a\"]",
                &["`ward.names`", "1 names", "resources = 4"],
            ),
            (
                "[ward]\nprecedence = 1.5",
                &["`ward.precedence`", "[0, 1]", "1.5"],
            ),
            (
                "[ward]\nprecedence = \"some\"",
                &["`ward.precedence`", "string"],
            ),
            ("ward = 3", &["`ward`", "expected a table"]),
            (
                "[arrivals]\nsteps = [0, 2, 1, 3]",
                &[
                    "`arrivals.steps`",
                    "entry 2 (1)",
                    "entry 1 (2)",
                    "must not decrease",
                ],
            ),
            (
                "[arrivals]\nsteps = [0, 2]",
                &["`arrivals.steps`", "2 steps", "patients = 3"],
            ),
            (
                "[arrivals]\nsteps = [0, -2, 3]",
                &["`arrivals.steps`", "entry 1", "integer -2"],
            ),
            (
                "[arrivals]\nrate = 0",
                &["`arrivals.rate`", "positive number", "0"],
            ),
            (
                "[arrivals]\nsteps = [0, 0, 4294967295]",
                &[
                    "`arrivals.steps`",
                    "entry 2 (4294967295)",
                    "after step 5000000",
                ],
            ),
            (
                "[arrivals]\nrate = 1e-9",
                &["`arrivals.rate`", "over about", "more than 5000000"],
            ),
            (
                "[arrivals]\nrate = 1\nsteps = [0, 0, 0]",
                &["`arrivals`", "not both", "steps = [0, 0, 0]", "rate = 1"],
            ),
            (
                "[arrivals]\nrate = [0.25, 0.8]\nsteps = [0, 0, 0]",
                &["`arrivals`", "not both", "rate = [0.25, 0.8]"],
            ),
            (
                "[arrivals]\nrate = []",
                &["`arrivals.rate`", "non-empty list", "found an empty list"],
            ),
            (
                "[arrivals]\nrate = [0.25, 0]",
                &["`arrivals.rate`", "entry 1", "positive number", "found 0"],
            ),
            (
                "[arrivals]\nrate = [0.25, -2]",
                &["`arrivals.rate`", "entry 1", "found -2"],
            ),
            (
                "[arrivals]\nrate = nan",
                &["`arrivals.rate`", "positive number", "found NaN"],
            ),
            (
                "[arrivals]\nrate = [1, inf]",
                &["`arrivals.rate`", "entry 1", "found inf"],
            ),
            (
                "[arrivals]\nrate = [0.5, 1e-9]",
                &[
                    "`arrivals.rate`",
                    "entry 1",
                    "0.000000001 patients per step",
                    "over about",
                    "more than 5000000",
                ],
            ),
            (
                "[arrivals]\nrate = [0.8, 2, 0.8]",
                &["`arrivals.rate`", "entry 2", "0.8 is listed twice"],
            ),
            (
                "[arrivals]\nrate = [0.8, \"fast\"]",
                &["`arrivals.rate`", "entry 1", "string \"fast\""],
            ),
            (
                "[arrivals]\nrate = true",
                &["`arrivals.rate`", "boolean true"],
            ),
            ("[arrivals]\n", &["`arrivals`", "steps = [..] or rate = R"]),
            (
                "[arrivals]\nwhen = 3",
                &["`arrivals.when`", "unknown field"],
            ),
        ];
        for (tables, words) in cases {
            let text = if tables.starts_with('[') {
                format!("{GOOD}\n{tables}\n")
            } else {
                format!("{tables}\n{GOOD}")
            };
            let msg = parse(&text).expect_err(tables);
            assert!(msg.starts_with("s.toml: "), "{msg}");
            assert!(!msg.contains('\n'), "one line: {msg}");
            for w in *words {
                assert!(msg.contains(w), "{tables}: {msg} lacks {w}");
            }
        }
        // What runs only on the paper's ward is refused with it.
        let learned = parse(&format!(
            "beliefs = \"learned\"\n{GOOD}\n[ward]\ncopies = 2\n"
        ))
        .expect_err("learned");
        assert!(
            learned.contains("`beliefs`") && learned.contains("[ward]"),
            "{learned}"
        );
        // UCT runs every ward (docs/model.md "Where each part stands").
        parse(&format!(
            "{}\n[arrivals]\nrate = 1\n",
            GOOD.replace("\"fcfs\"]", "\"uct\"]")
        ))
        .expect("uct with arrivals");
        // A partial order over 20 positions has too many states.
        let big = GOOD
            .replace("resources = 4", "resources = 20")
            .replace("pathway_length = 4", "pathway_length = 20");
        let msg = parse(&format!("{big}\n[ward]\nprecedence = 0.2\n")).expect_err("too big");
        assert!(
            msg.contains("`pathway_length`") && msg.contains("resource states"),
            "{msg}"
        );
        parse(&format!("{big}\n")).expect("the chain of 20 is small");
    }

    /// A ward with named conditions, without the sizes they fix.
    const NAMED: &str = r#"
name = "ed"
patients = [2, 3]
horizon = 8
draws = 2
trials = 3
mechanisms = ["regret-iterative", "fcfs"]
seed = 7

[ward]
names = ["triage", "bloods", "x-ray", "ct"]

[[ward.condition]]
name = "minor"
pathway = ["triage"]
share = 3

[[ward.condition]]
name = "chest pain"
pathway = ["bloods", "triage", "x-ray", "ct"]
after = { bloods = ["triage"], x-ray = ["triage"], ct = ["bloods", "x-ray"] }
criticality = 1.5
share = 1
"#;

    #[test]
    fn named_conditions_fix_the_sizes_and_sort_their_pathways() {
        let s = parse(NAMED).expect("valid");
        assert_eq!(s.resources, vec![4]);
        assert_eq!(s.conditions, 2);
        assert_eq!(s.pathway_length, vec![4], "the longest pathway");
        assert_eq!(s.ward.feature(), Some("[[ward.condition]]"));
        let [minor, chest] = &s.ward.conditions[..] else {
            panic!("two conditions")
        };
        assert_eq!(minor.name, "minor");
        assert_eq!(minor.pathway, vec![0]);
        assert!(minor.after.is_empty(), "no `after`: a chain");
        assert_eq!(minor.criticality, None);
        assert_eq!(minor.share, Some(3.0));
        // bloods was listed before triage, which it must follow: sorted,
        // triage first, then the listed order among the free.
        assert_eq!(chest.pathway, vec![0, 1, 2, 3]);
        assert_eq!(chest.after, vec![0, 0b1, 0b1, 0b110]);
        assert_eq!(chest.criticality, Some(1.5));
        // An order that already is a linear extension is kept.
        let kept = parse(&NAMED.replace(
            "[\"bloods\", \"triage\", \"x-ray\", \"ct\"]",
            "[\"triage\", \"x-ray\", \"bloods\", \"ct\"]",
        ))
        .expect("valid");
        assert_eq!(kept.ward.conditions[1].pathway, vec![0, 2, 1, 3]);
        assert_eq!(kept.ward.conditions[1].after, vec![0, 0b1, 0b1, 0b110]);
        // The sizes they fix may be written out.
        let written = format!("resources = 4\nconditions = 2\npathway_length = 4\n{NAMED}");
        assert_eq!(parse(&written).expect("valid"), s);
        // Every point has them.
        assert!(s.points().iter().all(|p| (
            p.point.resources,
            p.point.conditions,
            p.point.pathway_length
        ) == (4, 2, 4)));
    }

    #[test]
    fn bad_named_conditions_name_the_field_and_the_value() {
        // (what replaces what in NAMED, words the one-line error must hold)
        let cases: &[(&str, &str, &[&str])] = &[
            (
                "name = \"minor\"",
                "name = \"minor\"\nbeds = 2",
                &["`ward.condition[0].beds`", "unknown field", "name, pathway, after"],
            ),
            (
                "pathway = [\"triage\"]",
                "pathway = [\"triage\", \"mri\"]",
                &["`ward.condition[0].pathway`", "\"minor\"", "\"mri\"", "not a resource", "triage, bloods, x-ray, ct"],
            ),
            (
                "pathway = [\"triage\"]",
                "pathway = [\"triage\", \"triage\"]",
                &["`ward.condition[0].pathway`", "\"triage\" is listed twice"],
            ),
            (
                "pathway = [\"triage\"]",
                "pathway = []",
                &["`ward.condition[0].pathway`", "non-empty list", "array []"],
            ),
            (
                "pathway = [\"triage\"]",
                "pathway = [3]",
                &["`ward.condition[0].pathway`", "resource name", "integer 3"],
            ),
            (
                "pathway = [\"triage\"]",
                "",
                &["`ward.condition[0].pathway`", "missing"],
            ),
            (
                "ct = [\"bloods\", \"x-ray\"]",
                "ct = [\"bloods\", \"x-ray\"], triage = [\"ct\"]",
                &["`ward.condition[1].after`", "\"chest pain\"", "a cycle: ", "triage -> ", "ct -> triage"],
            ),
            (
                "ct = [\"bloods\", \"x-ray\"]",
                "ct = [\"ct\"]",
                &["`ward.condition[1].after`", "\"ct\" after itself"],
            ),
            (
                "ct = [\"bloods\", \"x-ray\"]",
                "ct = [\"mri\"]",
                &["`ward.condition[1].after`", "\"mri\" is not a resource"],
            ),
            (
                "pathway = [\"bloods\", \"triage\", \"x-ray\", \"ct\"]",
                "pathway = [\"bloods\", \"triage\", \"x-ray\"]",
                &["`ward.condition[1].after`", "\"ct\" is not on its pathway"],
            ),
            (
                "ct = [\"bloods\", \"x-ray\"]",
                "ct = \"bloods\"",
                &["`ward.condition[1].after`", "ct = expected a list", "string \"bloods\""],
            ),
            (
                "after = { bloods = [\"triage\"], x-ray = [\"triage\"], ct = [\"bloods\", \"x-ray\"] }",
                "after = 3",
                &["`ward.condition[1].after`", "expected a table", "integer 3"],
            ),
            (
                "criticality = 1.5",
                "criticality = 3",
                &["`ward.condition[1].criticality`", "[1, 2]", "found 3"],
            ),
            (
                "criticality = 1.5",
                "criticality = \"high\"",
                &["`ward.condition[1].criticality`", "expected a number", "string \"high\""],
            ),
            (
                "share = 3",
                "share = 0",
                &["`ward.condition[0].share`", "positive number", "found 0"],
            ),
            (
                "share = 3",
                "share = -1.5",
                &["`ward.condition[0].share`", "found -1.5"],
            ),
            (
                "share = 1\n",
                "\n",
                &["`ward.condition[1].share`", "every condition or to none", "\"minor\" has one", "\"chest pain\" has none"],
            ),
            (
                "name = \"chest pain\"",
                "name = \"minor\"",
                &["`ward.condition[1].name`", "\"minor\" is the name of condition 0 too"],
            ),
            (
                "name = \"minor\"",
                "name = \"\"",
                &["`ward.condition[0].name`", "non-empty string"],
            ),
            (
                "names = [\"triage\", \"bloods\", \"x-ray\", \"ct\"]",
                "copies = 1",
                &["`ward.names`", "missing", "[[ward.condition]]"],
            ),
            (
                "names = [\"triage\", \"bloods\", \"x-ray\", \"ct\"]",
                "names = [\"triage\", \"bloods\", \"x-ray\", \"ct\"]\ncopies = [1, 0, 1, 1]",
                &["`ward.copies`", "entry 1", "integer 0"],
            ),
            (
                "names = [\"triage\", \"bloods\", \"x-ray\", \"ct\"]",
                "names = [\"triage\", \"bloods\", \"x-ray\", \"ct\"]\nprecedence = 0.5",
                &["`ward.precedence`", "not both"],
            ),
            (
                "seed = 7",
                "seed = 7\nresources = [4, 5]",
                &["`ward.names`", "4 names", "resources = 5"],
            ),
            (
                "seed = 7",
                "seed = 7\nresources = [4, 4]",
                &["`resources`", "[4, 4]", "fixes it to the 4 resources"],
            ),
            (
                "seed = 7",
                "seed = 7\nconditions = 3",
                &["`conditions`", "3, but [[ward.condition]] names 2 conditions"],
            ),
            (
                "seed = 7",
                "seed = 7\npathway_length = [3, 4]",
                &["`pathway_length`", "[3, 4]", "longest pathway, 4"],
            ),
            (
                "seed = 7",
                "seed = 7\nbeliefs = \"learned\"",
                &["`beliefs`", "[[ward.condition]]"],
            ),
        ];
        for (from, to, words) in cases {
            assert!(NAMED.contains(from), "{from}");
            let text = NAMED.replacen(from, to, 1);
            let msg = parse(&text).expect_err(to);
            assert!(msg.starts_with("s.toml: "), "{msg}");
            assert!(!msg.contains('\n'), "one line: {msg}");
            for w in *words {
                assert!(msg.contains(w), "{to:?}: {msg:?} lacks {w:?}");
            }
        }
        // A pathway whose states would not fit.
        let names: Vec<String> = (0..30).map(|r| format!("\"r{r}\"")).collect();
        let big = format!(
            "name = \"big\"\npatients = 2\nhorizon = 4\ndraws = 1\ntrials = 1\nmechanisms = [\"fcfs\"]\nseed = 1\n[ward]\nnames = [{0}]\n[[ward.condition]]\nname = \"all\"\npathway = [{0}]\nafter = {{}}\n",
            names.join(", ")
        );
        let msg = parse(&big).expect_err("too many states");
        assert!(
            msg.contains("`ward.condition[0].pathway`") && msg.contains("resource states"),
            "{msg}"
        );
        // The same 30 resources as a chain are small.
        parse(&big.replace("after = {}\n", "")).expect("a chain of 30");
    }

    #[test]
    fn uct_refuses_populations_it_cannot_key() {
        let text = GOOD
            .replace("patients = [2, 3]", "patients = [2, 65]")
            .replace("\"fcfs\"]", "\"uct\"]");
        let msg = parse(&text).expect_err("65 patients with uct");
        assert!(msg.contains("`patients`") && msg.contains("65"), "{msg}");
        // Without uct the same sizes are fine.
        let text = GOOD.replace("patients = [2, 3]", "patients = [2, 65]");
        assert!(parse(&text).is_ok());
    }

    /// Each bad input and the words its one-line error must contain.
    #[test]
    fn bad_files_name_the_field_and_the_value() {
        let cases: &[(&str, &str, &[&str])] = &[
            (
                "seed = 7",
                "seed = 7\ncolour = 3",
                &["s.toml", "`colour`", "unknown field"],
            ),
            (
                "draws = 2",
                "draws = \"two\"",
                &["`draws`", "string \"two\""],
            ),
            ("draws = 2", "draws = 0", &["`draws`", "integer 0"]),
            ("trials = 3", "trials = -3", &["`trials`", "integer -3"]),
            (
                "patients = [2, 3]",
                "patients = [2, 0]",
                &["`patients`", "entry 1", "integer 0"],
            ),
            (
                "patients = [2, 3]",
                "patients = []",
                &["`patients`", "empty list"],
            ),
            (
                "pathway_length = 4",
                "pathway_length = 5",
                &["`pathway_length`", "5", "resources = 4"],
            ),
            (
                "horizon = \"10N\"",
                "horizon = 0",
                &["`horizon`", "integer 0"],
            ),
            (
                "horizon = \"10N\"",
                "horizon = \"0N\"",
                &["`horizon`", "\"0N\""],
            ),
            (
                "horizon = \"10N\"",
                "horizon = \"ten\"",
                &["`horizon`", "\"ten\""],
            ),
            (
                "mechanisms = [\"regret-iterative\", \"fcfs\"]",
                "mechanisms = [\"regret-iterative\", \"lottery\"]",
                &["`mechanisms`", "entry 1", "\"lottery\""],
            ),
            ("seed = 7", "seed = -1", &["`seed`", "integer -1"]),
            ("seed = 7", "", &["`seed`", "missing"]),
            (
                "seed = 7",
                "seed = = 7",
                &["s.toml", "not valid TOML", "line"],
            ),
        ];
        for (from, to, words) in cases {
            let text = GOOD.replace(from, to);
            let msg = parse(&text).expect_err(to);
            assert!(!msg.contains('\n'), "one line: {msg}");
            for w in *words {
                assert!(msg.contains(w), "{to:?}: {msg:?} lacks {w:?}");
            }
        }
    }
}

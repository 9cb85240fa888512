//! The ward beyond the paper's (docs/model.md §10): the `[ward]` table's
//! copies, durations, names and precedence, its named conditions
//! (`[[ward.condition]]`, §10.3), and `[arrivals]`, each checked against
//! the sweep it runs in.

use super::raw::{self, Deferred};
use super::sweep::SweepPoint;
use super::values::{positive, show};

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

/// The number of resources `[ward] names` gives when the file names its
/// conditions (`[[ward.condition]]`), `None` when it does not. It is read
/// before the sizes it fixes, and so before `[ward]`'s own checks
/// ([`read`]), which report a `[ward]` that is no table.
pub(super) fn named_resources(
    ward: Option<&Deferred<raw::Ward>>,
) -> Result<Option<u32>, (String, String)> {
    let Some(ward) = ward.and_then(Deferred::peek) else {
        return Ok(None);
    };
    if ward.condition.is_none() {
        return Ok(None);
    }
    match ward.names.as_deref() {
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
pub(super) fn named_sizes(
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
pub(super) fn read(
    table: Option<&Deferred<raw::Ward>>,
    arrivals: Option<&Deferred<raw::Arrivals>>,
    resources: &[u32],
    patients: &[u32],
    pathway_length: &[u32],
) -> Result<Ward, (String, String)> {
    let mut ward = Ward::default();
    let field = |t: &str, k: &str| format!("{t}.{k}");
    if let Some(table) = table {
        let t = table.open("ward")?;
        if let Some(v) = t.copies.as_deref() {
            ward.copies = per_resource(v, field("ward", "copies"), resources)?;
        }
        if let Some(v) = t.durations.as_deref() {
            let d = per_resource(v, field("ward", "durations"), resources)?;
            if d.max() > u32::from(u16::MAX) {
                return Err((
                    field("ward", "durations"),
                    format!("{} steps is more than the most, {}", d.max(), u16::MAX),
                ));
            }
            ward.durations = d;
        }
        if let Some(v) = t.names.as_deref() {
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
        if let Some(v) = t.precedence.as_deref() {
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
        if let Some(v) = &t.condition {
            if t.precedence.is_some() {
                return Err((
                    field("ward", "precedence"),
                    "give either precedence or [[ward.condition]] (whose `after` orders each pathway), not both".into(),
                ));
            }
            ward.conditions = named_conditions(v, &ward.names, &ward.durations)?;
        }
    }
    if let Some(table) = arrivals {
        let t = table.open("arrivals")?;
        ward.arrivals = match (t.steps.as_deref(), t.rate.as_deref()) {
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

/// `[ward] copies` or `durations` at field `f`: one positive value for
/// every resource, or a list with one per resource of every `resources`.
fn per_resource(
    v: &toml::Value,
    f: String,
    resources: &[u32],
) -> Result<PerResource, (String, String)> {
    let value = match v {
        toml::Value::Array(items) => PerResource::List(
            items
                .iter()
                .enumerate()
                .map(|(i, item)| positive(item).map_err(|m| (f.clone(), format!("entry {i}: {m}"))))
                .collect::<Result<_, _>>()?,
        ),
        v => PerResource::All(positive(v).map_err(|m| (f.clone(), m))?),
    };
    if let PerResource::List(list) = &value {
        if let Some(&m) = resources.iter().find(|&&m| m as usize != list.len()) {
            return Err((
                f,
                format!(
                    "{} entries, but resources = {m}: one per resource, or one value for all",
                    list.len()
                ),
            ));
        }
    }
    Ok(value)
}

/// The longest pathway a patient's resource state can hold: one bit per
/// position in a `u64` (`agent::model::ResourceState`).
pub const MAX_PATHWAY: usize = 64;

/// `[[ward.condition]]`: each entry's `name`, `pathway` (resource names of
/// `[ward] names`, distinct), optional `after = { resource = [resources
/// that must precede it] }`, `criticality` in `[1, 2]` and `share`.
fn named_conditions(
    list: &Deferred<Vec<Deferred<raw::Condition>>>,
    names: &[String],
    durations: &PerResource,
) -> Result<Vec<NamedCondition>, (String, String)> {
    let v = list.value();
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
    for (i, item) in list.read("ward.condition")?.iter().enumerate() {
        let at = |key: &str| format!("ward.condition[{i}].{key}");
        let t = item.open(&format!("ward.condition[{i}]"))?;
        let name = match t.name.as_deref() {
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
        let listed: Vec<u32> = match t.pathway.as_deref() {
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
        let before: Option<Vec<u64>> = match t.after.as_deref() {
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
        let number =
            |v: Option<&toml::Value>, key: &str| -> Result<Option<f64>, (String, String)> {
                match v {
                    None => Ok(None),
                    Some(toml::Value::Float(x)) => Ok(Some(*x)),
                    Some(toml::Value::Integer(x)) => Ok(Some(*x as f64)),
                    Some(v) => Err((
                        at(key),
                        format!("condition \"{name}\": expected a number, found {}", show(v)),
                    )),
                }
            };
        let criticality = number(t.criticality.as_deref(), "criticality")?;
        if let Some(c) = criticality.filter(|c| !(1.0..=2.0).contains(c)) {
            return Err((
                at("criticality"),
                format!("condition \"{name}\": expected a criticality in [1, 2] (the paper's range), found {c}"),
            ));
        }
        let share = number(t.share.as_deref(), "share")?;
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

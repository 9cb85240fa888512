//! The Python classes and functions: `Scenario`, `Population`, `Solution`,
//! `WardCore` (which `aucmdp.env.WardEnv` wraps) and the command line's
//! documents. Every error is an `aucmdp.Error` (a `ValueError`) whose
//! message is the line the command line prints after `error: `.

use crate::solution;
use crate::ward::{self, Layout, StepError, Ward};
use numpy::{PyArray1, PyArrayMethods};
use protocol::{Bid, BidKind, Health};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString, PyTuple};
use scenario::commands::{self, flags, flags::SizeFlags};
use std::path::PathBuf;
use std::sync::Arc;

pyo3::create_exception!(
    aucmdp,
    Error,
    PyValueError,
    "A bad input or a failed run: the message is the line `scenario` prints after `error: `."
);

/// The command line's `error: {e:#}`, without `error: `.
fn err(e: anyhow::Error) -> PyErr {
    Error::new_err(format!("{e:#}"))
}

fn msg(m: impl Into<String>) -> PyErr {
    Error::new_err(m.into())
}

/// A `serde_json::Value` as Python objects (dicts, lists, ints, floats).
fn to_py<'py>(py: Python<'py>, value: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    pythonize::pythonize(py, value).map_err(PyErr::from)
}

/// A command's document, built with the interpreter released: its error
/// an `aucmdp.Error` with the command line's line, its value as Python
/// objects.
fn document<'py>(
    py: Python<'py>,
    build: impl Send + FnOnce() -> anyhow::Result<serde_json::Value>,
) -> PyResult<Bound<'py, PyAny>> {
    let doc = py.detach(build).map_err(err)?;
    to_py(py, &doc)
}

/// A method by the command line's name, or its error.
fn method(name: &str) -> PyResult<scenario::Method> {
    flags::method(name).map_err(err)
}

/// A scenario file, parsed and validated.
#[pyclass(module = "aucmdp", frozen)]
#[derive(Debug)]
pub struct Scenario {
    inner: scenario::Scenario,
    path: PathBuf,
}

#[pymethods]
impl Scenario {
    /// Loads and validates a scenario file (TOML).
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Scenario> {
        let inner = scenario::Scenario::load(&path).map_err(|e| err(e.into()))?;
        Ok(Scenario { inner, path })
    }

    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }
    #[getter]
    fn seed(&self) -> u64 {
        self.inner.seed
    }
    #[getter]
    fn draws(&self) -> u32 {
        self.inner.draws
    }
    #[getter]
    fn trials(&self) -> u32 {
        self.inner.trials
    }
    /// The methods the scenario compares, by name.
    #[getter]
    fn mechanisms(&self) -> Vec<&'static str> {
        self.inner.mechanisms.iter().map(|m| m.name()).collect()
    }

    /// The sweep points, in the order `point=` indexes them: each a dict
    /// of `patients`, `resources`, `conditions`, `pathway_length`,
    /// `horizon`, `beliefs` and `rate`.
    fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let points: Vec<serde_json::Value> = self
            .inner
            .points()
            .iter()
            .map(|p| {
                serde_json::json!({
                    "patients": p.point.patients,
                    "resources": p.point.resources,
                    "conditions": p.point.conditions,
                    "pathway_length": p.point.pathway_length,
                    "horizon": p.horizon,
                    "beliefs": p.beliefs.name(),
                    "rate": p.rate,
                })
            })
            .collect();
        to_py(py, &serde_json::Value::Array(points))
    }

    /// One draw of a sweep point: by `point` (an index into `points()`),
    /// or by sizes as the command line gives them (`patients`, and
    /// `resources`, `pathway_length`, `beliefs`, `rate` where the scenario
    /// sweeps them).
    #[pyo3(signature = (draw=0, *, point=None, patients=None, resources=None, pathway_length=None, beliefs=None, rate=None))]
    #[allow(clippy::too_many_arguments)]
    fn draw(
        &self,
        py: Python<'_>,
        draw: u32,
        point: Option<usize>,
        patients: Option<u32>,
        resources: Option<u32>,
        pathway_length: Option<u32>,
        beliefs: Option<String>,
        rate: Option<f64>,
    ) -> PyResult<Population> {
        let population = match (point, patients) {
            (Some(_), Some(_)) => return Err(msg("give point or patients, not both")),
            (Some(i), None) => py.detach(|| flags::population_at(&self.path, &self.inner, i, draw)),
            (None, patients) => {
                let patients = match (patients, self.inner.patients.as_slice()) {
                    (Some(n), _) => n,
                    (None, [only]) => *only,
                    (None, sizes) => {
                        return Err(msg(format!(
                            "--patients is needed: {} sweeps it over {sizes:?}",
                            self.path.display()
                        )))
                    }
                };
                let size = size_flags(patients, resources, pathway_length, beliefs, rate);
                py.detach(|| flags::population(&self.path, &self.inner, &size, draw))
            }
        }
        .map_err(err)?;
        Ok(Population {
            inner: Arc::new(population),
            uct: self.inner.uct,
            names: (0..self.inner.resources.iter().copied().max().unwrap_or(0) as usize)
                .map(|r| self.inner.ward.name(r))
                .collect(),
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "Scenario({:?}, name={:?})",
            self.path.display().to_string(),
            self.inner.name
        )
    }
}

/// One draw of a sweep point: every patient's model and solved MDP, the
/// ward's copies, durations and arrivals.
#[pyclass(module = "aucmdp", frozen)]
#[derive(Debug)]
pub struct Population {
    inner: Arc<scenario::Population>,
    uct: scenario::planners::uct::UctConfig,
    names: Vec<String>,
}

#[pymethods]
impl Population {
    #[getter]
    fn n_patients(&self) -> usize {
        self.inner.n_patients()
    }
    #[getter]
    fn n_resources(&self) -> usize {
        self.inner.n_resources()
    }
    #[getter]
    fn pathway_length(&self) -> u32 {
        self.inner.point.point.pathway_length
    }
    /// Each patient's own horizon `tau`, counted from its arrival.
    #[getter]
    fn horizon(&self) -> u32 {
        self.inner.horizon()
    }
    /// The run's steps: the last arrival plus `tau`.
    #[getter]
    fn run_steps(&self) -> u32 {
        self.inner.run_steps()
    }
    #[getter]
    fn draw(&self) -> u32 {
        self.inner.draw
    }
    #[getter]
    fn seed(&self) -> u64 {
        self.inner.seed
    }
    #[getter]
    fn beliefs(&self) -> &'static str {
        self.inner.point.beliefs.name()
    }
    #[getter]
    fn arrivals(&self) -> Vec<u32> {
        self.inner.arrivals.clone()
    }
    #[getter]
    fn copies(&self) -> Vec<u32> {
        self.inner.copies.clone()
    }
    #[getter]
    fn durations(&self) -> Vec<u32> {
        self.inner.durations.clone()
    }
    /// The resources' labels (the scenario's `[ward] names`, or `r<i>`).
    #[getter]
    fn resource_names(&self) -> Vec<String> {
        self.names[..self.inner.n_resources().min(self.names.len())].to_vec()
    }

    /// `scenario inspect --json`'s document for one patient.
    fn inspect<'py>(&self, py: Python<'py>, patient: usize) -> PyResult<Bound<'py, PyAny>> {
        self.check(patient)?;
        to_py(
            py,
            &scenario::output::report::inspect_json(&self.inner, patient),
        )
    }

    /// One patient's model: inspect's document without its `states`.
    fn model<'py>(&self, py: Python<'py>, patient: usize) -> PyResult<Bound<'py, PyAny>> {
        self.check(patient)?;
        let mut doc = scenario::output::report::inspect_json(&self.inner, patient);
        if let serde_json::Value::Object(map) = &mut doc {
            map.remove("states");
        }
        to_py(py, &doc)
    }

    /// One patient's solved MDP: `V`, the regret and `Q` as arrays.
    fn solve(&self, patient: usize) -> PyResult<Solution> {
        self.check(patient)?;
        Ok(Solution {
            population: Arc::clone(&self.inner),
            index: patient,
            own: None,
        })
    }

    /// One trial of `mechanism`: `scenario simulate --json`'s document.
    fn simulate<'py>(
        &self,
        py: Python<'py>,
        mechanism: &str,
        trial: u32,
    ) -> PyResult<Bound<'py, PyAny>> {
        let method = method(mechanism)?;
        document(py, || {
            commands::simulate::of_population(&self.inner, self.uct, method, trial)
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "Population(patients={}, resources={}, pathway_length={}, horizon={}, draw={})",
            self.inner.n_patients(),
            self.inner.n_resources(),
            self.inner.point.point.pathway_length,
            self.inner.horizon(),
            self.inner.draw
        )
    }
}

impl Population {
    fn check(&self, patient: usize) -> PyResult<()> {
        let n = self.inner.n_patients();
        if patient >= n {
            return Err(msg(format!(
                "--patient: {patient} is out of range for --patients {n} (0..{n})"
            )));
        }
        Ok(())
    }
}

/// One patient's solved MDP (see the `solution` module for the axes).
#[pyclass(module = "aucmdp", frozen)]
#[derive(Debug)]
pub struct Solution {
    population: Arc<scenario::Population>,
    index: usize,
    /// The policy, where it is not the draw's own: one a trial under
    /// `learned` or `priced` beliefs has given the patient.
    own: Option<Arc<agent::Policy>>,
}

impl Solution {
    fn policy(&self) -> &agent::Policy {
        self.own
            .as_deref()
            .unwrap_or(&self.population.policies[self.index])
    }
}

fn array<'py>(py: Python<'py>, data: Vec<f64>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, data)
        .reshape(shape.to_vec())?
        .into_any())
}

fn bid_kind(kind: &str) -> PyResult<BidKind> {
    match kind {
        "regret" => Ok(BidKind::Regret),
        "value" => Ok(BidKind::Value),
        other => Err(msg(format!(
            "kind: unknown bid kind \"{other}\" (known: regret, value)"
        ))),
    }
}

#[pymethods]
impl Solution {
    /// The patient's index in its population.
    #[getter]
    fn patient(&self) -> usize {
        self.index
    }
    #[getter]
    fn horizon(&self) -> u32 {
        self.population.horizon()
    }
    #[getter]
    fn pathway(&self) -> Vec<u32> {
        self.population.patients[self.index].pathway.clone()
    }
    /// True on the paper's pathway, where inspect prints `had`/`have` and
    /// the regret and `Q` have one entry per state.
    #[getter]
    fn chain(&self) -> bool {
        solution::is_chain(&self.population, self.index)
    }
    /// The resource states along the last axis of `value`, as inspect
    /// writes them.
    #[getter]
    fn states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let chain = self.chain();
        let states: Vec<_> = solution::states(&self.population, self.index)
            .into_iter()
            .map(|s| solution::state_json(chain, s))
            .collect();
        to_py(py, &serde_json::Value::Array(states))
    }
    /// `V` as `(tau, 3, S)`.
    #[getter]
    fn value<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let a = solution::arrays(&self.population, self.index, self.policy());
        array(py, a.value, &a.value_shape)
    }
    /// The regret, `(tau, 3, S)` on the paper's pathway, `(tau, 3, S, K)`
    /// beyond it.
    #[getter]
    fn regret<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let a = solution::arrays(&self.population, self.index, self.policy());
        array(py, a.regret, &a.bid_shape)
    }
    /// `Q`, shaped as `regret`.
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let a = solution::arrays(&self.population, self.index, self.policy());
        array(py, a.q, &a.bid_shape)
    }
    /// `(value, regret, q)` at once (one pass over the states).
    fn arrays<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let a = solution::arrays(&self.population, self.index, self.policy());
        PyTuple::new(
            py,
            [
                array(py, a.value, &a.value_shape)?,
                array(py, a.regret, &a.bid_shape)?,
                array(py, a.q, &a.bid_shape)?,
            ],
        )
    }

    /// The bids this patient makes in a state: `[(resource, amount)]`,
    /// one per eligible resource whose regret is positive, by pathway
    /// position; `kind` "regret" or "value" (`Q`). `step` is its own step
    /// (since its arrival), `health` 0, 1, 2 (healthy, sick, critical),
    /// `had` the `Had` positions as a bit set, `holding` the held position
    /// (negative for none) and `left` the steps of that use left. The
    /// simulator's agents bid exactly this (`agent::Patient::request`).
    #[pyo3(signature = (kind, step, health, had, holding=-1, left=0))]
    fn bids(
        &self,
        kind: &str,
        step: u32,
        health: usize,
        had: u64,
        holding: i64,
        left: u32,
    ) -> PyResult<Vec<(u32, f64)>> {
        let kind = bid_kind(kind)?;
        let health = Health::from_index(health)
            .ok_or_else(|| msg(format!("health: {health} is not 0, 1 or 2")))?;
        let model = &self.population.patients[self.index];
        let policy = self.policy();
        let k = model.k();
        let state = agent::ResourceState {
            had,
            have: u8::try_from(holding)
                .ok()
                .map(|position| agent::model::Hold {
                    position,
                    left: left.min(u32::from(u16::MAX)) as u16,
                }),
        };
        if had >> k.min(63) != 0 && k < 64
            || state.have.is_some_and(|h| u32::from(h.position) >= k)
            || policy
                .space()
                .index(policy.twins().canonical(state))
                .is_none()
        {
            return Err(msg(format!(
                "the state (had {had:#b}, holding {holding}, left {left}) is not one of patient {}'s pathway",
                self.index
            )));
        }
        if step >= policy.horizon() || model.k() == 0 {
            return Ok(Vec::new());
        }
        Ok(policy.bids(kind, step, health, state).collect())
    }

    fn __repr__(&self) -> String {
        format!(
            "Solution(patient={}, horizon={}, pathway={:?})",
            self.index,
            self.population.horizon(),
            self.population.patients[self.index].pathway
        )
    }
}

/// The size arguments of the module's functions, as the command line's.
fn size_flags(
    patients: u32,
    resources: Option<u32>,
    pathway_length: Option<u32>,
    beliefs: Option<String>,
    rate: Option<f64>,
) -> SizeFlags {
    SizeFlags {
        patients,
        resources,
        pathway_length,
        beliefs,
        rate,
    }
}

/// `scenario simulate FILE --patients N --mechanism NAME --draw D --trial T --json`.
#[pyfunction]
#[pyo3(signature = (file, *, patients, mechanism, draw, trial, resources=None, pathway_length=None, beliefs=None, rate=None))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
    py: Python<'py>,
    file: PathBuf,
    patients: u32,
    mechanism: &str,
    draw: u32,
    trial: u32,
    resources: Option<u32>,
    pathway_length: Option<u32>,
    beliefs: Option<String>,
    rate: Option<f64>,
) -> PyResult<Bound<'py, PyAny>> {
    let request = commands::simulate::Request {
        file: &file,
        size: size_flags(patients, resources, pathway_length, beliefs, rate),
        mechanism,
        draw,
        trial,
        plot: None,
    };
    document(py, || Ok(commands::simulate::run(&request)?.document()))
}

/// `scenario inspect FILE --patients N --draw D --patient P --json`.
#[pyfunction]
#[pyo3(signature = (file, *, patients, draw, patient, resources=None, pathway_length=None, beliefs=None, rate=None))]
#[allow(clippy::too_many_arguments)]
fn inspect<'py>(
    py: Python<'py>,
    file: PathBuf,
    patients: u32,
    draw: u32,
    patient: u32,
    resources: Option<u32>,
    pathway_length: Option<u32>,
    beliefs: Option<String>,
    rate: Option<f64>,
) -> PyResult<Bound<'py, PyAny>> {
    let request = commands::inspect::Request {
        file: &file,
        size: size_flags(patients, resources, pathway_length, beliefs, rate),
        draw,
        patient,
    };
    document(py, || commands::inspect::document(&request))
}

/// `scenario allocate --mechanism NAME FILE --json`'s document for a
/// matrix from `matrix`.
fn allocate<'py>(
    py: Python<'py>,
    mechanism: &str,
    matrix: commands::allocate::Matrix<'_>,
) -> PyResult<Bound<'py, PyAny>> {
    let request = commands::allocate::Request { mechanism, matrix };
    document(py, || Ok(commands::allocate::run(&request)?.document()))
}

/// `scenario allocate --mechanism NAME FILE --json`, on the bid matrix in
/// `file`.
#[pyfunction]
fn allocate_file<'py>(
    py: Python<'py>,
    mechanism: &str,
    file: PathBuf,
) -> PyResult<Bound<'py, PyAny>> {
    allocate(py, mechanism, commands::allocate::Matrix::File(&file))
}

/// [`allocate_file`] on a bid matrix's JSON text; `name` stands for the
/// file in errors.
#[pyfunction]
fn allocate_text<'py>(
    py: Python<'py>,
    mechanism: &str,
    text: &str,
    name: PathBuf,
) -> PyResult<Bound<'py, PyAny>> {
    let matrix = commands::allocate::Matrix::Text { text, name: &name };
    allocate(py, mechanism, matrix)
}

/// `scenario optimum FILE --json`.
#[pyfunction]
fn optimum(py: Python<'_>, file: PathBuf) -> PyResult<Bound<'_, PyAny>> {
    document(py, || commands::optimum::document(&file))
}

/// `scenario bound FILE --json`.
#[pyfunction]
fn bound(py: Python<'_>, file: PathBuf) -> PyResult<Bound<'_, PyAny>> {
    document(py, || commands::bound::document(&file))
}

/// The names of the mechanisms (and `uct`), as the command line knows
/// them.
#[pyfunction]
fn mechanisms() -> Vec<&'static str> {
    scenario::Method::names()
}

/// This thread's CPU time, in seconds: the benchmark's clock, which other
/// processes on a shared machine do not move.
fn thread_cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the call's duration.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// The Rust simulator's own cost, for the benchmark beside the ward:
/// `trials` trials of `mechanism` on `population` (trials `0..trials`),
/// and the patient-steps they took (patients taking part, summed over
/// steps). Returns `(wall seconds, CPU seconds of this thread,
/// patient_steps)`.
#[pyfunction]
fn simulator_cost(
    py: Python<'_>,
    population: &Bound<'_, Population>,
    mechanism: &str,
    trials: u32,
) -> PyResult<(f64, f64, u64)> {
    let method = method(mechanism)?;
    let pop = Arc::clone(&population.get().inner);
    let uct = population.get().uct;
    py.detach(|| {
        let mut sim = scenario::Simulator::with_uct(uct);
        // The steps are counted on a recorded run; the time is taken
        // without recording, as `scenario run` runs its trials.
        let mut steps = 0u64;
        for trial in 0..trials {
            let out = sim.run(&pop, method, trial, true)?;
            steps += out.trace.len() as u64;
        }
        let started = std::time::Instant::now();
        let cpu = thread_cpu_seconds();
        for trial in 0..trials {
            std::hint::black_box(sim.run(&pop, method, trial, false)?);
        }
        let cpu = thread_cpu_seconds() - cpu;
        Ok::<_, auctioneer::MechanismError>((started.elapsed().as_secs_f64(), cpu, steps))
    })
    .map_err(|e| err(e.into()))
}

/// The ward a `WardEnv` steps: one trial of a population under a bid
/// mechanism, the agents' bids in, observations, rewards and ends out, as
/// the dicts a PettingZoo `ParallelEnv` returns.
#[pyclass(module = "aucmdp")]
#[derive(Debug)]
pub struct WardCore {
    ward: Ward,
    names: Vec<Py<PyString>>,
    granted_key: Py<PyString>,
    /// Each name object's address to its patient (`names` keeps them
    /// alive, so the addresses stay theirs).
    by_ptr: std::collections::HashMap<usize, usize>,
    /// The action's keys, interned: a lookup by them hashes nothing.
    bid_key: Py<PyString>,
    amount_key: Py<PyString>,
    /// Who took part in the step under way.
    acting: Vec<usize>,
    /// Per patient, whether it took part in the last step.
    acted: Vec<bool>,
    buf: Vec<f64>,
    amounts: Vec<f64>,
    flags: Vec<bool>,
    bids: Vec<Bid>,
    /// Who reports from the step just made (scratch).
    out: Vec<usize>,
    /// The last step's reporting agents and their dict of `None`s.
    template: Option<(Vec<usize>, Py<PyDict>)>,
    /// Each patient's `Solution` as last handed out, with the count of
    /// its policy's changes it was made at (cleared at every reset).
    solutions: Vec<Option<(u32, Py<Solution>)>>,
}

/// A dict of agent names to values, as a `ParallelEnv` returns them.
type PerAgent<'py> = Bound<'py, PyDict>;
/// The agents taking part in the next step.
type Agents = Vec<Py<PyString>>;
type ResetOut<'py> = (PerAgent<'py>, PerAgent<'py>, Agents);
type StepOut<'py> = (
    PerAgent<'py>,
    PerAgent<'py>,
    PerAgent<'py>,
    PerAgent<'py>,
    PerAgent<'py>,
    Agents,
);

type Matrix<'py, T> = Bound<'py, numpy::PyArray2<T>>;
type Vector<'py, T> = Bound<'py, PyArray1<T>>;
type BatchObs<'py> = (Matrix<'py, f64>, Vector<'py, bool>);
type BatchBids<'py> = (Matrix<'py, i8>, Matrix<'py, f64>);
type BatchOut<'py> = (
    Matrix<'py, f64>,
    Vector<'py, f64>,
    Vector<'py, bool>,
    Vector<'py, bool>,
    Vector<'py, bool>,
);

/// An `N x M` matrix's shape, checked.
fn check_shape(what: &str, shape: &[usize], n: usize, m: usize) -> PyResult<()> {
    if shape != [n, m] {
        return Err(msg(format!(
            "{what}: expected a {n} x {m} array (patients by resources), found shape {shape:?}"
        )));
    }
    Ok(())
}

/// An `N x M` flag matrix, flat.
fn extract_matrix_flags(
    v: &Bound<'_, PyAny>,
    n: usize,
    m: usize,
    out: &mut Vec<bool>,
) -> PyResult<()> {
    use numpy::{PyArray2, PyUntypedArrayMethods};
    out.clear();
    let copied = if let Ok(a) = v.cast::<PyArray2<i8>>() {
        check_shape("bid", a.shape(), n, m)?;
        a.to_vec()
            .map(|xs| out.extend(xs.iter().map(|&x| x != 0)))
            .is_ok()
    } else if let Ok(a) = v.cast::<PyArray2<bool>>() {
        check_shape("bid", a.shape(), n, m)?;
        a.to_vec().map(|xs| out.extend(xs)).is_ok()
    } else {
        false
    };
    if !copied {
        let rows: Vec<Vec<f64>> = v.extract()?;
        let shape = [rows.len(), rows.first().map_or(0, Vec::len)];
        check_shape("bid", &shape, n, m)?;
        out.clear();
        for row in &rows {
            check_shape("bid", &[n, row.len()], n, m)?;
            out.extend(row.iter().map(|&x| x != 0.0));
        }
    }
    Ok(())
}

/// An `N x M` amount matrix, flat.
fn extract_matrix_amounts(
    v: &Bound<'_, PyAny>,
    n: usize,
    m: usize,
    out: &mut Vec<f64>,
) -> PyResult<()> {
    use numpy::{PyArray2, PyUntypedArrayMethods};
    out.clear();
    if let Ok(a) = v.cast::<PyArray2<f64>>() {
        check_shape("amount", a.shape(), n, m)?;
        if let Ok(xs) = a.to_vec() {
            out.extend(xs);
            return Ok(());
        }
    }
    let rows: Vec<Vec<f64>> = v.extract()?;
    check_shape(
        "amount",
        &[rows.len(), rows.first().map_or(0, Vec::len)],
        n,
        m,
    )?;
    for row in &rows {
        check_shape("amount", &[n, row.len()], n, m)?;
        out.extend(row);
    }
    Ok(())
}

/// `--mechanism NAME` where only a bid mechanism will do: the ward's
/// patients bid, and UCT reads every patient's model instead.
fn bid_mechanism(name: &str) -> PyResult<auctioneer::Mechanism> {
    match method(name)? {
        scenario::Method::Auction(m) => Ok(m),
        scenario::Method::Uct => Err(msg(
            "--mechanism: uct is a centralised planner that reads every patient's model; the ward runs the bid mechanisms only",
        )),
    }
}

/// Patient `i`'s agent name.
pub fn agent_name(i: usize) -> String {
    format!("patient_{i}")
}

/// The patient an agent's name names: `patient_<i>`, `i` below `n`
/// written without leading zeros.
fn agent_index(name: &str, n: usize) -> Option<usize> {
    let digits = name.strip_prefix("patient_")?;
    if digits.is_empty() || digits.len() > 1 && digits.starts_with('0') {
        return None;
    }
    let i: usize = digits.parse().ok()?;
    (i < n).then_some(i)
}

/// A flag vector (`MultiBinary`'s int8, or bools, ints, floats). numpy
/// arrays are read with `to_vec`, a copy taken at once, rather than
/// through a readonly borrow, whose bookkeeping cost more than the rest of
/// a step.
// The action arrays are read in place, without numpy's borrow tracking:
// the GIL is held from the read to the copy and no Python code runs in
// between, so nothing can write them meanwhile.
fn extract_flags(v: &Bound<'_, PyAny>, out: &mut Vec<bool>) -> PyResult<()> {
    out.clear();
    let copied = if let Ok(a) = v.cast::<PyArray1<i8>>() {
        unsafe { a.as_slice() }.map(|xs| out.extend(xs.iter().map(|&x| x != 0)))
    } else if let Ok(a) = v.cast::<PyArray1<bool>>() {
        unsafe { a.as_slice() }.map(|xs| out.extend_from_slice(xs))
    } else if let Ok(a) = v.cast::<PyArray1<i64>>() {
        unsafe { a.as_slice() }.map(|xs| out.extend(xs.iter().map(|&x| x != 0)))
    } else {
        let xs: Vec<f64> = v.extract()?;
        out.extend(xs.iter().map(|&x| x != 0.0));
        Ok(())
    };
    if copied.is_err() {
        // Not contiguous: read it element by element.
        let xs: Vec<f64> = v.extract()?;
        out.clear();
        out.extend(xs.iter().map(|&x| x != 0.0));
    }
    Ok(())
}

fn extract_amounts(v: &Bound<'_, PyAny>, out: &mut Vec<f64>) -> PyResult<()> {
    out.clear();
    match v.cast::<PyArray1<f64>>().map(|a| unsafe { a.as_slice() }) {
        Ok(Ok(xs)) => out.extend_from_slice(xs),
        _ => out.extend(v.extract::<Vec<f64>>()?),
    }
    Ok(())
}

#[pymethods]
impl WardCore {
    #[new]
    #[pyo3(signature = (population, mechanism, model=false))]
    fn new(
        py: Python<'_>,
        population: &Bound<'_, Population>,
        mechanism: &str,
        model: bool,
    ) -> PyResult<WardCore> {
        let mechanism = bid_mechanism(mechanism)?;
        let pop = Arc::clone(&population.get().inner);
        let ward = Ward::new(pop, mechanism, model);
        let n = ward.n_patients();
        let len = ward.layout().len();
        let names: Vec<Py<PyString>> = (0..n)
            .map(|i| PyString::intern(py, &agent_name(i)).unbind())
            .collect();
        Ok(WardCore {
            by_ptr: names
                .iter()
                .enumerate()
                .map(|(i, name)| (name.as_ptr() as usize, i))
                .collect(),
            names,
            granted_key: PyString::intern(py, "granted").unbind(),
            bid_key: PyString::intern(py, "bid").unbind(),
            amount_key: PyString::intern(py, "amount").unbind(),
            acting: Vec::new(),
            acted: vec![false; n],
            buf: vec![0.0; len],
            amounts: Vec::new(),
            flags: Vec::new(),
            bids: Vec::new(),
            out: Vec::new(),
            template: None,
            solutions: (0..n).map(|_| None).collect(),
            ward,
        })
    }

    /// Every agent's name, by patient.
    #[getter]
    fn possible_agents(&self, py: Python<'_>) -> Vec<Py<PyString>> {
        self.names.iter().map(|n| n.clone_ref(py)).collect()
    }
    #[getter]
    fn n_resources(&self) -> usize {
        self.ward.layout().m
    }
    #[getter]
    fn pathway_length(&self) -> usize {
        self.ward.layout().k
    }
    #[getter]
    fn mechanism(&self) -> &'static str {
        self.ward.mechanism().name()
    }
    #[getter]
    fn trial(&self) -> u32 {
        self.ward.trial()
    }
    /// The step under way (the run's, from 0).
    #[getter]
    fn step_index(&self) -> u32 {
        self.ward.step_index()
    }
    #[getter]
    fn finished(&self) -> bool {
        self.ward.finished()
    }
    /// Where each field sits in an observation: name to `(start, stop)`.
    #[getter]
    fn layout(&self) -> Vec<(&'static str, usize, usize)> {
        let l = self.ward.layout();
        let mut out = vec![
            ("step", Layout::STEP, Layout::STEP + 1),
            ("health", Layout::HEALTH, Layout::HEALTH + 1),
            ("had", Layout::HAD, Layout::HAD + l.k),
            ("holding", l.holding(), l.holding() + 1),
            ("left", l.left(), l.left() + 1),
            ("eligible", l.eligible(), l.eligible() + l.m),
        ];
        if l.model {
            out.extend([
                ("pathway", l.pathway(), l.pathway() + l.k),
                ("health_model", l.health_model(), l.health_model() + 12),
                ("obtention", l.obtention(), l.obtention() + 6),
                ("criticality", l.criticality(), l.criticality() + 1),
            ]);
        }
        out
    }
    /// The bounds of every observation: `(low, high)`.
    fn observation_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let l = self.ward.layout();
        let pop = self.ward.population();
        let n = l.len();
        let mut low = vec![0.0; n];
        let mut high = vec![1.0; n];
        high[Layout::STEP] = f64::from(pop.horizon().saturating_sub(1));
        high[Layout::HEALTH] = 2.0;
        low[l.holding()] = -1.0;
        high[l.holding()] = l.k.saturating_sub(1) as f64;
        high[l.left()] = f64::from(pop.durations.iter().copied().max().unwrap_or(1).max(1) - 1);
        if l.model {
            for j in 0..l.k {
                low[l.pathway() + j] = -1.0;
                high[l.pathway() + j] = l.m.saturating_sub(1) as f64;
            }
            high[l.criticality()] = f64::INFINITY;
        }
        (low, high)
    }

    /// The agents taking part in the step under way.
    fn agents(&self, py: Python<'_>) -> Vec<Py<PyString>> {
        self.present_names(py)
    }

    /// Back to step 0 of `trial`: `(observations, infos)` of the agents
    /// taking part.
    fn reset<'py>(&mut self, py: Python<'py>, trial: u32) -> PyResult<ResetOut<'py>> {
        self.ward.reset(trial);
        self.solutions.fill_with(|| None);
        let obs = PyDict::new(py);
        let infos = PyDict::new(py);
        self.acting.clear();
        for i in 0..self.ward.n_patients() {
            if self.ward.present(i) {
                self.acting.push(i);
                let o = self.observation(py, i);
                let name = self.names[i].bind(py);
                obs.set_item(name, o)?;
                infos.set_item(name, PyDict::new(py))?;
            }
        }
        Ok((obs, infos, self.present_names(py)))
    }

    /// One step: `actions` maps an agent to `{"bid": flags, "amount":
    /// amounts}` (one per resource; an agent left out, or with `None`,
    /// bids nothing). Returns `(observations, rewards, terminations,
    /// truncations, infos, agents)`: the first five for every agent that
    /// took part or has just arrived, `agents` those taking part in the
    /// next step.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyDict>,
    ) -> PyResult<StepOut<'py>> {
        if self.ward.finished() {
            return Err(msg(StepError::Finished.to_string()));
        }
        let n = self.ward.n_patients();
        let m = self.ward.layout().m;
        self.bids.clear();
        for (key, action) in actions.iter() {
            let name = key
                .cast::<PyString>()
                .map_err(|_| msg(format!("actions: the key {key} is not an agent's name")))?;
            // The env hands out its own name objects: most keys are them.
            let i = match self.by_pointer(name) {
                Some(i) => i,
                None => {
                    let name = name.to_str()?;
                    agent_index(name, n)
                        .ok_or_else(|| msg(format!("actions: no agent is named {name:?}")))?
                }
            };
            if action.is_none() {
                continue;
            }
            if !self.ward.present(i) {
                return Err(msg(format!(
                    "actions: {} is not in the ward at step {}",
                    agent_name(i),
                    self.ward.step_index()
                )));
            }
            let (bid_key, amount_key) = (self.bid_key.bind(py), self.amount_key.bind(py));
            let (flags, amounts) = match action.cast::<PyDict>() {
                Ok(d) => (d.get_item(bid_key)?, d.get_item(amount_key)?),
                Err(_) => (
                    Some(action.get_item(bid_key)?),
                    Some(action.get_item(amount_key)?),
                ),
            };
            let (Some(flags), Some(amounts)) = (flags, amounts) else {
                return Err(msg(format!(
                    "actions: {}'s action needs \"bid\" and \"amount\"",
                    agent_name(i)
                )));
            };
            extract_flags(&flags, &mut self.flags)?;
            extract_amounts(&amounts, &mut self.amounts)?;
            if self.flags.len() != m || self.amounts.len() != m {
                return Err(msg(format!(
                    "actions: {}'s \"bid\" and \"amount\" need one entry per resource ({m}), found {} and {}",
                    agent_name(i),
                    self.flags.len(),
                    self.amounts.len()
                )));
            }
            for r in 0..m {
                if self.flags[r] {
                    self.bids.push(Bid {
                        patient: i as u32,
                        resource: r as u32,
                        amount: self.amounts[r],
                    });
                }
            }
        }
        let acting = std::mem::take(&mut self.acting);
        for &i in &acting {
            self.acted[i] = true;
        }
        self.ward
            .step(&self.bids)
            .map_err(|e| msg(format!("actions: {e}")))?;
        // Who reports: those that took part, then the new arrivals; and
        // who takes part next: those still here, and the new arrivals.
        let took_part = acting.len();
        let mut out = std::mem::take(&mut self.out);
        out.clear();
        out.extend_from_slice(&acting);
        self.acting = acting;
        self.acting.clear();
        for i in 0..n {
            if self.ward.present(i) {
                self.acting.push(i);
                if !self.acted[i] {
                    out.push(i);
                }
            }
        }
        self.acted.fill(false);
        let template = self.template(py, &out)?;
        let [obs, rewards, terms, truncs, infos] = [(); 5].map(|_| template.copy());
        let (obs, rewards, terms, truncs, infos) = (obs?, rewards?, terms?, truncs?, infos?);
        let granted_key = self.granted_key.clone_ref(py).into_bound(py);
        for (j, &i) in out.iter().enumerate() {
            let o = self.observation(py, i);
            let name = self.names[i].bind(py);
            obs.set_item(name, o)?;
            let info = PyDict::new(py);
            if j < took_part {
                rewards.set_item(name, self.ward.reward(i))?;
                let discharged = self.ward.discharged(i);
                terms.set_item(name, discharged)?;
                truncs.set_item(name, !discharged && self.ward.ended(i))?;
                info.set_item(&granted_key, self.ward.granted(i))?;
            } else {
                rewards.set_item(name, 0.0)?;
                terms.set_item(name, false)?;
                truncs.set_item(name, false)?;
            }
            infos.set_item(name, info)?;
        }
        self.out = out;
        let agents = self.present_names(py);
        Ok((obs, rewards, terms, truncs, infos, agents))
    }

    /// Every patient's observation (`N x L`, a row per patient) and who
    /// takes part in the step under way (`N`).
    fn observe_batch<'py>(&mut self, py: Python<'py>) -> PyResult<BatchObs<'py>> {
        let n = self.ward.n_patients();
        let l = self.ward.layout().len();
        let mut obs = vec![0.0; n * l];
        for (i, row) in obs.chunks_mut(l.max(1)).enumerate().take(n) {
            self.ward.observe(i, row);
        }
        let present: Vec<bool> = (0..n).map(|i| self.ward.present(i)).collect();
        Ok((
            PyArray1::from_vec(py, obs).reshape([n, l])?,
            PyArray1::from_vec(py, present),
        ))
    }

    /// One step from arrays, for the whole ward at once: `bid` (`N x M`
    /// flags) and `amount` (`N x M`), a row per patient; the rows of
    /// patients not taking part are ignored. Returns `(observations,
    /// rewards, terminated, truncated, present)`: a row or entry per
    /// patient, the reward and ends of those that took part (0 and false
    /// for the others), `present` those taking part in the next step.
    fn step_batch<'py>(
        &mut self,
        py: Python<'py>,
        bid: &Bound<'py, PyAny>,
        amount: &Bound<'py, PyAny>,
    ) -> PyResult<BatchOut<'py>> {
        if self.ward.finished() {
            return Err(msg(StepError::Finished.to_string()));
        }
        let n = self.ward.n_patients();
        let m = self.ward.layout().m;
        extract_matrix_flags(bid, n, m, &mut self.flags)?;
        extract_matrix_amounts(amount, n, m, &mut self.amounts)?;
        self.bids.clear();
        let mut acted = vec![false; n];
        for (i, was) in acted.iter_mut().enumerate() {
            if !self.ward.present(i) {
                continue;
            }
            *was = true;
            for r in 0..m {
                if self.flags[i * m + r] {
                    self.bids.push(Bid {
                        patient: i as u32,
                        resource: r as u32,
                        amount: self.amounts[i * m + r],
                    });
                }
            }
        }
        self.ward
            .step(&self.bids)
            .map_err(|e| msg(format!("actions: {e}")))?;
        let mut rewards = vec![0.0; n];
        let mut terms = vec![false; n];
        let mut truncs = vec![false; n];
        for i in (0..n).filter(|&i| acted[i]) {
            rewards[i] = self.ward.reward(i);
            terms[i] = self.ward.discharged(i);
            truncs[i] = !terms[i] && self.ward.ended(i);
        }
        self.acting.clear();
        self.acting.extend((0..n).filter(|&i| self.ward.present(i)));
        let (obs, present) = self.observe_batch(py)?;
        Ok((
            obs,
            PyArray1::from_vec(py, rewards),
            PyArray1::from_vec(py, terms),
            PyArray1::from_vec(py, truncs),
            present,
        ))
    }

    /// What the simulator's agents would bid now, each from its own solved
    /// MDP at its own state (`agent::Patient::request`, as
    /// `scenario::world::step::collect_bids` asks it): `(bid, amount)` as
    /// `step_batch` takes them. `kind` "regret" or "value" chooses the
    /// amount; by default the mechanism's (a declaration of every eligible
    /// resource under `fcfs` and `sickest-first`).
    #[pyo3(signature = (kind=None))]
    fn paper_bids<'py>(&self, py: Python<'py>, kind: Option<&str>) -> PyResult<BatchBids<'py>> {
        let mechanism = self.ward.mechanism();
        let request = match kind {
            Some(k) => agent::Request::Bid(bid_kind(k)?),
            None if mechanism.uses_attributes() => agent::Request::Eligibility,
            None => agent::Request::Bid(mechanism.bid_kind()),
        };
        let pop = self.ward.population();
        let n = self.ward.n_patients();
        let m = self.ward.layout().m;
        let mut flags = vec![0i8; n * m];
        let mut amounts = vec![0.0; n * m];
        let t = self.ward.step_index();
        for i in (0..n).filter(|&i| self.ward.present(i)) {
            let p = self.ward.patient(i);
            for b in p.request(&pop.patients[i], self.ward.policy(i), request, t) {
                flags[i * m + b.resource as usize] = 1;
                amounts[i * m + b.resource as usize] = b.amount;
            }
        }
        Ok((
            PyArray1::from_vec(py, flags).reshape([n, m])?,
            PyArray1::from_vec(py, amounts).reshape([n, m])?,
        ))
    }

    /// Patient `i`'s observation now.
    fn observe<'py>(
        &mut self,
        py: Python<'py>,
        patient: usize,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        if patient >= self.ward.n_patients() {
            return Err(msg(format!("patient: {patient} is out of range")));
        }
        Ok(self.observation(py, patient))
    }

    /// Every grant so far: `[step, patient, resource]`, as `scenario
    /// simulate --json`'s `allocations`.
    fn allocations(&self) -> Vec<(u32, u32, u32)> {
        self.ward
            .allocations()
            .iter()
            .map(|(t, g)| (*t, g.patient, g.resource))
            .collect()
    }

    /// Each patient's total reward so far, summed in step order.
    fn totals(&self) -> Vec<f64> {
        self.ward.totals().to_vec()
    }

    /// The trial's document so far, as `scenario simulate --json` prints
    /// it for a finished trial.
    fn document<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let pop = self.ward.population();
        let outcome = scenario::TrialOutcome {
            rewards: self.ward.totals().to_vec(),
            allocations: self.ward.allocations().to_vec(),
            trace: Vec::new(),
        };
        to_py(
            py,
            &scenario::output::report::simulate_json(
                pop.n_patients() as u32,
                scenario::Method::Auction(self.ward.mechanism()),
                pop.draw,
                self.ward.trial(),
                &outcome,
            ),
        )
    }

    /// The patient's solved MDP as it plans with it now: its own, or
    /// under `learned` and `priced` beliefs the one the trial so far has
    /// given it. The same object until that policy changes.
    fn policy(&mut self, py: Python<'_>, patient: usize) -> PyResult<Py<Solution>> {
        if patient >= self.ward.n_patients() {
            return Err(msg(format!("patient: {patient} is out of range")));
        }
        let changes = self.ward.policy_changes(patient);
        if let Some((c, s)) = &self.solutions[patient] {
            if *c == changes {
                return Ok(s.clone_ref(py));
            }
        }
        let own = (changes > 0).then(|| Arc::new(self.ward.policy(patient).clone()));
        let s = Py::new(
            py,
            Solution {
                population: Arc::clone(self.ward.population()),
                index: patient,
                own,
            },
        )?;
        self.solutions[patient] = Some((changes, s.clone_ref(py)));
        Ok(s)
    }

    /// The prices of the last solve under `beliefs = "priced"`, `(from,
    /// prices)`: the step the solve was made at and a row per step from
    /// it, a price per resource. `None` under the other modes.
    fn prices<'py>(&self, py: Python<'py>) -> PyResult<Option<(u32, Matrix<'py, f64>)>> {
        let Some(p) = self.ward.prices() else {
            return Ok(None);
        };
        let m = p.m as usize;
        let rows = p.prices.len().checked_div(m).unwrap_or(0);
        Ok(Some((
            p.from,
            PyArray1::from_slice(py, &p.prices).reshape([rows, m])?,
        )))
    }
}

impl WardCore {
    /// The patient whose name object `name` is, if it is one of ours.
    /// A dict of `keys`' names, each to `None`, in that order: the step's
    /// five dicts are its copies. A copy takes the template's table as it
    /// is, where filling an empty dict grows and rehashes it again and
    /// again; the set of agents changes only when one arrives or leaves.
    fn template<'py>(&mut self, py: Python<'py>, keys: &[usize]) -> PyResult<Bound<'py, PyDict>> {
        if self.template.as_ref().is_some_and(|(k, _)| k == keys) {
            if let Some((_, d)) = &self.template {
                return Ok(d.bind(py).clone());
            }
        }
        let d = PyDict::new(py);
        for &i in keys {
            d.set_item(self.names[i].bind(py), py.None())?;
        }
        self.template = Some((keys.to_vec(), d.clone().unbind()));
        Ok(d)
    }

    fn by_pointer(&self, name: &Bound<'_, PyString>) -> Option<usize> {
        self.by_ptr.get(&(name.as_ptr() as usize)).copied()
    }

    fn observation<'py>(&mut self, py: Python<'py>, i: usize) -> Bound<'py, PyArray1<f64>> {
        self.ward.observe(i, &mut self.buf);
        PyArray1::from_slice(py, &self.buf)
    }

    fn present_names(&self, py: Python<'_>) -> Vec<Py<PyString>> {
        self.acting
            .iter()
            .map(|&i| self.names[i].clone_ref(py))
            .collect()
    }
}

/// The resource state an observation's fields show (the policies read it
/// back with this): `(had bit set, holding, left)`.
#[pyfunction]
fn observed_state(had: Vec<f64>, holding: f64, left: f64) -> (u64, i64, u32) {
    let s = ward::state_of(&had, holding, left);
    (
        s.had,
        s.have.map_or(-1, |h| i64::from(h.position)),
        s.have.map_or(0, |h| u32::from(h.left)),
    )
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("Error", m.py().get_type::<Error>())?;
    m.add_class::<Scenario>()?;
    m.add_class::<Population>()?;
    m.add_class::<Solution>()?;
    m.add_class::<WardCore>()?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(inspect, m)?)?;
    m.add_function(wrap_pyfunction!(allocate_file, m)?)?;
    m.add_function(wrap_pyfunction!(allocate_text, m)?)?;
    m.add_function(wrap_pyfunction!(optimum, m)?)?;
    m.add_function(wrap_pyfunction!(bound, m)?)?;
    m.add_function(wrap_pyfunction!(mechanisms, m)?)?;
    m.add_function(wrap_pyfunction!(simulator_cost, m)?)?;
    m.add_function(wrap_pyfunction!(observed_state, m)?)?;
    Ok(())
}

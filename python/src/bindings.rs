//! The Python classes and functions: `Scenario`, `Population`, `Solution`
//! and the command line's documents (`WardCore`, which `aucmdp.env.WardEnv`
//! wraps, is in the `ward_core` module). Every error is an `aucmdp.Error`
//! (a `ValueError`) whose message is the line the command line prints
//! after `error: `.

use crate::solution;
use crate::ward;
use numpy::{PyArray1, PyArrayMethods};
use protocol::{BidKind, Health};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;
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
pub(crate) fn err(e: anyhow::Error) -> PyErr {
    Error::new_err(format!("{e:#}"))
}

pub(crate) fn msg(m: impl Into<String>) -> PyErr {
    Error::new_err(m.into())
}

/// A `serde_json::Value` as Python objects (dicts, lists, ints, floats).
pub(crate) fn to_py<'py>(
    py: Python<'py>,
    value: &serde_json::Value,
) -> PyResult<Bound<'py, PyAny>> {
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
pub(crate) fn method(name: &str) -> PyResult<scenario::Method> {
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
    pub(crate) inner: Arc<scenario::Population>,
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
    pub(crate) population: Arc<scenario::Population>,
    pub(crate) index: usize,
    /// The policy, where it is not the draw's own: one a trial under
    /// `learned` or `priced` beliefs has given the patient.
    pub(crate) own: Option<Arc<agent::Policy>>,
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

pub(crate) fn bid_kind(kind: &str) -> PyResult<BidKind> {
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
pub(crate) fn thread_cpu_seconds() -> f64 {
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

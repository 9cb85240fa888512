//! `WardCore`, the ward a `WardEnv` steps: the agents' actions in, the
//! dicts (or, batched, the arrays) of a PettingZoo `ParallelEnv` out, over
//! [`crate::ward::Ward`].

use crate::bindings::{bid_kind, method, msg, to_py, Population, Solution};
use crate::recycle::Pool;
use crate::ward::{Layout, StepError, Ward};
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use protocol::Bid;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use std::sync::Arc;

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
    /// Per patient, whether the actions being read gave it one already.
    given: Vec<bool>,
    buf: Vec<f64>,
    amounts: Vec<f64>,
    flags: Vec<bool>,
    bids: Vec<Bid>,
    /// Who reports from the step just made (scratch).
    out: Vec<usize>,
    /// The last step's reporting agents and their dicts of `False`, of
    /// `0.0` and (kept observations) of their arrays: the step's dicts are
    /// copies of them.
    template: Option<Templates>,
    /// Scratch for [`Templates::shift`], a mark per patient.
    marks: Vec<u8>,
    /// Under `reuse_observations`, every patient's one observation array.
    kept: Option<Kept>,
    /// Otherwise, the arrays observations are given in, each written
    /// again only once nothing outside holds it.
    pool: Pool,
    /// Each patient's `Solution` as last handed out, with the count of
    /// its policy's changes it was made at (cleared at every reset).
    solutions: Vec<Option<(u32, Py<Solution>)>>,
}

/// The dicts a step's are copies of, for the agents reporting in it
/// (the set changes only when one arrives or leaves). A copy takes the
/// template's table as it is, where filling an empty dict grows and
/// rehashes it again and again.
#[derive(Debug)]
struct Templates {
    keys: Vec<usize>,
    /// The entries the tables have held since they were made, removed
    /// ones included (a dict keeps a removed entry's slot until it grows):
    /// an upper bound, since growing drops them.
    entries: usize,
    /// Each agent to `False`.
    flags: Py<PyDict>,
    /// Each agent to `0.0`.
    zeros: Py<PyDict>,
    /// Under kept observations, each agent to its own array.
    views: Option<Py<PyDict>>,
}

/// Under `reuse_observations`, every patient's observation array, made
/// once: row `i` of `block` is patient `i`'s, written in place by every
/// step and reset.
#[derive(Debug)]
struct Kept {
    block: Py<PyArray2<f64>>,
    rows: Vec<Py<PyArray1<f64>>>,
    /// The block's data and shape as made: numpy lets Python resize it
    /// (`resize(refcheck=False)`), and then it is no longer written.
    data: usize,
    shape: [usize; 2],
}

impl Kept {
    fn new(
        py: Python<'_>,
        n: usize,
        len: usize,
        dtype: &Bound<'_, numpy::PyArrayDescr>,
    ) -> PyResult<Kept> {
        use numpy::PyUntypedArrayMethods;
        let block = PyArray2::<f64>::zeros(py, [n, len], false);
        let rows = (0..n)
            .map(|i| row_view(&block, i, len, dtype).map(Bound::unbind))
            .collect::<PyResult<_>>()?;
        Ok(Kept {
            data: block.data() as usize,
            shape: [block.shape()[0], block.shape()[1]],
            block: block.unbind(),
            rows,
        })
    }

    /// That the block is still where and as it was made: checked before a
    /// step or reset is taken, so that a refusal leaves the trial as it
    /// was.
    fn check(&self, py: Python<'_>) -> PyResult<()> {
        use numpy::PyUntypedArrayMethods;
        let block = self.block.bind(py);
        if block.data() as usize != self.data || block.shape() != self.shape {
            return Err(msg(
                "reuse_observations: the observations' arrays were resized or reallocated (their base's resize); they can no longer be written",
            ));
        }
        Ok(())
    }

    /// Writes patients' observations into their rows, each made in `buf`
    /// first and copied over: no Rust reference is ever made into memory
    /// that numpy's arrays share.
    fn write(
        &self,
        py: Python<'_>,
        ward: &Ward,
        patients: &[usize],
        buf: &mut Vec<f64>,
    ) -> PyResult<()> {
        self.check(py)?;
        let len = ward.layout().len();
        let block = self.block.bind(py);
        buf.resize(len, 0.0);
        for &i in patients {
            ward.observe(i, buf);
            // SAFETY: row `i` is within the block (a row per patient, its
            // data and shape checked above); the copy is of plain numbers
            // with the GIL held (another thread's numpy loop that releases
            // it could race, as with any array shared between threads).
            unsafe {
                std::ptr::copy_nonoverlapping(buf.as_ptr(), block.data().add(i * len), len);
            }
        }
        Ok(())
    }
}

impl Templates {
    /// Moves the templates to `keys` in place, by removing the agents that
    /// left and adding those that came, if that gives `keys` in its order
    /// (those staying first, in their order, then those arriving) and
    /// leaves few enough removed slots that a copy still takes the table
    /// whole (CPython copies a dict key by key once more than a third of
    /// its slots are removed ones). True if it did; false, unchanged, if not.
    /// At most steps only a few agents come or go, where making the
    /// templates anew sets every agent in both.
    fn shift(
        &mut self,
        py: Python<'_>,
        keys: &[usize],
        names: &[Py<PyString>],
        rows: Option<&[Py<PyArray1<f64>>]>,
        marks: &mut Vec<u8>,
    ) -> PyResult<bool> {
        // Whether each patient reports in the new set.
        const IS: u8 = 1;
        marks.clear();
        marks.resize(names.len(), 0);
        for &k in keys {
            marks[k] |= IS;
        }
        let mut staying = 0;
        for &k in &self.keys {
            if marks[k] & IS != 0 {
                if keys.get(staying) != Some(&k) {
                    return Ok(false);
                }
                staying += 1;
            }
        }
        // `keys[staying..]` are the arrivals: every agent of both sets is
        // matched above.
        let entries = self.entries + (keys.len() - staying);
        if entries * 2 > keys.len() * 3 {
            return Ok(false);
        }
        let (flags, zeros) = (self.flags.bind(py), self.zeros.bind(py));
        let views = self.views.as_ref().map(|v| v.bind(py));
        for &k in self.keys.iter().filter(|&&k| marks[k] & IS == 0) {
            flags.del_item(names[k].bind(py))?;
            zeros.del_item(names[k].bind(py))?;
            if let Some(views) = views {
                views.del_item(names[k].bind(py))?;
            }
        }
        let (no, zero) = (false.into_pyobject(py)?, 0.0f64.into_pyobject(py)?);
        for &k in &keys[staying..] {
            put(flags, names[k].bind(py).as_any(), no.as_any())?;
            put(zeros, names[k].bind(py).as_any(), zero.as_any())?;
            if let (Some(views), Some(rows)) = (views, rows) {
                put(views, names[k].bind(py).as_any(), rows[k].bind(py).as_any())?;
            }
        }
        self.keys.clear();
        self.keys.extend_from_slice(keys);
        self.entries = entries;
        Ok(true)
    }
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
    Agents,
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
    out.clear();
    if let Some((kind, data)) = in_place(v, &[n, m], array_type(v.py())) {
        // SAFETY: `in_place` checked the shape, layout and element type.
        unsafe { push_flags(kind, data, n * m, out) };
        return Ok(());
    }
    for row in rows_of("bid", v, n, m)? {
        out.extend(row.iter().map(|&x| x != 0.0));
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
    out.clear();
    if let Some((Elements::F64, data)) = in_place(v, &[n, m], array_type(v.py())) {
        // SAFETY: `in_place` checked the shape, layout and element type.
        out.extend_from_slice(unsafe { std::slice::from_raw_parts(data as *const f64, n * m) });
        return Ok(());
    }
    for row in rows_of("amount", v, n, m)? {
        out.extend(row);
    }
    Ok(())
}

/// A matrix given otherwise (lists, another layout or type), row by row,
/// its shape checked.
fn rows_of(what: &str, v: &Bound<'_, PyAny>, n: usize, m: usize) -> PyResult<Vec<Vec<f64>>> {
    let rows: Vec<Vec<f64>> = v.extract()?;
    check_shape(what, &[rows.len(), rows.first().map_or(0, Vec::len)], n, m)?;
    for row in &rows {
        check_shape(what, &[n, row.len()], n, m)?;
    }
    Ok(rows)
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

/// The element types an action's arrays are read in place in.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Elements {
    I8,
    Bool,
    I64,
    F64,
}

/// `v`'s numbers in place, if it is a C-contiguous, aligned numpy array
/// of `shape` of native-order int8, bool, int64 or float64: the element
/// type and the raw data. `array_type` is numpy's array type. The array's
/// fields are read where they lie, without the calls (and the reference
/// counts) of a typed view: a step reads two arrays per agent.
fn in_place(
    v: &Bound<'_, PyAny>,
    shape: &[usize],
    array_type: *mut pyo3::ffi::PyTypeObject,
) -> Option<(Elements, *const u8)> {
    use numpy::npyffi::objects::{_PyArray_GET_ITEM_DATA, _PyDataType_GET_ITEM_DATA};
    use numpy::npyffi::{NPY_ARRAY_C_CONTIGUOUS, NPY_TYPES};
    let ptr = v.as_ptr();
    // SAFETY: a type check of a live object.
    if unsafe { pyo3::ffi::PyObject_TypeCheck(ptr, array_type) } == 0 {
        return None;
    }
    // SAFETY: `ptr` is a numpy array, so its object is a PyArrayObject
    // whose descriptor is a PyArray_Descr, both alive as long as `v`.
    let (a, d) = unsafe {
        let a = &*_PyArray_GET_ITEM_DATA(ptr.cast());
        (a, &*_PyDataType_GET_ITEM_DATA(a.descr))
    };
    if a.nd as usize != shape.len() || a.flags & NPY_ARRAY_C_CONTIGUOUS == 0 {
        return None;
    }
    // SAFETY: an array's `dimensions` hold `nd` lengths.
    let dims = unsafe { std::slice::from_raw_parts(a.dimensions, shape.len()) };
    if dims.iter().zip(shape).any(|(&d, &s)| d as usize != s) {
        return None;
    }
    let swapped = if cfg!(target_endian = "little") {
        b'>'
    } else {
        b'<'
    };
    if d.byteorder as u8 == swapped {
        return None;
    }
    let num = d.type_num;
    let kind = if num == NPY_TYPES::NPY_BYTE as i32 {
        Elements::I8
    } else if num == NPY_TYPES::NPY_BOOL as i32 {
        Elements::Bool
    } else if num == NPY_TYPES::NPY_DOUBLE as i32 {
        Elements::F64
    } else if num == NPY_TYPES::NPY_LONGLONG as i32
        || num == NPY_TYPES::NPY_LONG as i32 && std::mem::size_of::<std::ffi::c_long>() == 8
    {
        Elements::I64
    } else {
        return None;
    };
    let data = a.data as *const u8;
    // A view into a byte buffer may be unaligned for its elements (and an
    // empty one may have no data): those are read element by element.
    let align = match kind {
        Elements::I8 | Elements::Bool => 1,
        Elements::I64 | Elements::F64 => 8,
    };
    if data.is_null()
        || !(data as usize).is_multiple_of(align)
        || shape.iter().product::<usize>() == 0
    {
        return None;
    }
    Some((kind, data))
}

/// numpy's array type.
fn array_type(py: Python<'_>) -> *mut pyo3::ffi::PyTypeObject {
    // SAFETY: the GIL is held (`py`); numpy's API is loaded on first use.
    unsafe { numpy::npyffi::get_type_object(py, numpy::npyffi::NpyTypes::PyArray_Type) }
}

/// Appends `len` flags (nonzero is set) from raw data of `kind`.
///
/// # Safety
///
/// `data` holds `len` elements of `kind`, and nothing writes it during
/// the call.
unsafe fn push_flags(kind: Elements, data: *const u8, len: usize, out: &mut Vec<bool>) {
    // SAFETY: the caller's.
    unsafe {
        match kind {
            Elements::I8 => out.extend(
                std::slice::from_raw_parts(data as *const i8, len)
                    .iter()
                    .map(|&x| x != 0),
            ),
            Elements::Bool => out.extend(
                std::slice::from_raw_parts(data, len)
                    .iter()
                    .map(|&x| x != 0),
            ),
            Elements::I64 => out.extend(
                std::slice::from_raw_parts(data as *const i64, len)
                    .iter()
                    .map(|&x| x != 0),
            ),
            Elements::F64 => out.extend(
                std::slice::from_raw_parts(data as *const f64, len)
                    .iter()
                    .map(|&x| x != 0.0),
            ),
        }
    }
}

// The action arrays are read in place, without numpy's borrow tracking
// (whose bookkeeping cost more than the rest of a step): the GIL is held
// from the read to the copy and no Python code runs in between. A numpy
// loop of another thread that releases the GIL could still write one
// meanwhile: numpy's own borrow tracking does not guard against that
// either (it tracks borrows taken through it, not numpy's own writers).

/// A flag vector of `m` (`MultiBinary`'s int8, or bools, ints, floats;
/// a numpy array or any sequence of numbers). A vector of another length
/// is read whole, for the caller's error.
fn extract_flags(
    v: &Bound<'_, PyAny>,
    m: usize,
    array_type: *mut pyo3::ffi::PyTypeObject,
    out: &mut Vec<bool>,
) -> PyResult<()> {
    out.clear();
    match in_place(v, &[m], array_type) {
        // SAFETY: `in_place` checked the shape, layout and element type.
        Some((kind, data)) => unsafe { push_flags(kind, data, m, out) },
        None => {
            let xs: Vec<f64> = v.extract()?;
            out.extend(xs.iter().map(|&x| x != 0.0));
        }
    }
    Ok(())
}

/// An amount vector of `m` (as [`extract_flags`]).
fn extract_amounts(
    v: &Bound<'_, PyAny>,
    m: usize,
    array_type: *mut pyo3::ffi::PyTypeObject,
    out: &mut Vec<f64>,
) -> PyResult<()> {
    out.clear();
    match in_place(v, &[m], array_type) {
        // SAFETY: `in_place` checked the shape, layout and element type.
        Some((Elements::F64, data)) => {
            out.extend_from_slice(unsafe { std::slice::from_raw_parts(data as *const f64, m) })
        }
        _ => out.extend(v.extract::<Vec<f64>>()?),
    }
    Ok(())
}

// The step's own dict work goes through the C API: pyo3's `set_item`
// and dict iterator convert, count references and check the size around
// the same calls, which at a few per agent cost as much as the step.

/// `d[key] = value` (the dict takes its own references).
fn put(d: &Bound<'_, PyDict>, key: &Bound<'_, PyAny>, value: &Bound<'_, PyAny>) -> PyResult<()> {
    // SAFETY: live objects and the GIL held (the `Bound`s).
    if unsafe { pyo3::ffi::PyDict_SetItem(d.as_ptr(), key.as_ptr(), value.as_ptr()) } < 0 {
        return Err(PyErr::fetch(d.py()));
    }
    Ok(())
}

/// A dict's items by `PyDict_Next`, each a new reference: Python code
/// that runs meanwhile (an action's conversion) and changes the dict
/// cannot free them, and `PyDict_Next` stays within the table it finds.
struct Items<'a, 'py> {
    dict: &'a Bound<'py, PyDict>,
    pos: pyo3::ffi::Py_ssize_t,
}

impl<'a, 'py> Items<'a, 'py> {
    fn of(dict: &'a Bound<'py, PyDict>) -> Self {
        Items { dict, pos: 0 }
    }
}

impl<'py> Iterator for Items<'_, 'py> {
    type Item = (Bound<'py, PyAny>, Bound<'py, PyAny>);
    fn next(&mut self) -> Option<Self::Item> {
        let (mut key, mut value) = (std::ptr::null_mut(), std::ptr::null_mut());
        // SAFETY: a live dict, the GIL held; the borrowed key and value
        // are taken as new references at once.
        unsafe {
            if pyo3::ffi::PyDict_Next(self.dict.as_ptr(), &mut self.pos, &mut key, &mut value) == 0
            {
                return None;
            }
            let py = self.dict.py();
            Some((
                Bound::from_borrowed_ptr(py, key),
                Bound::from_borrowed_ptr(py, value),
            ))
        }
    }
}

#[pymethods]
impl WardCore {
    #[new]
    #[pyo3(signature = (population, mechanism, model=false, reuse_observations=false))]
    fn new(
        py: Python<'_>,
        population: &Bound<'_, Population>,
        mechanism: &str,
        model: bool,
        reuse_observations: bool,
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
            given: vec![false; n],
            buf: vec![0.0; len],
            amounts: Vec::new(),
            flags: Vec::new(),
            bids: Vec::new(),
            out: Vec::new(),
            template: None,
            marks: Vec::new(),
            kept: match reuse_observations {
                true => Some(Kept::new(py, n, len, &numpy::dtype::<f64>(py))?),
                false => None,
            },
            pool: Pool::new(n, len),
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
    /// How many observations `step` and `reset` gave in an array given
    /// before, and in a new one: `(reused, made)` (kept observations
    /// count in neither).
    #[getter]
    fn observation_arrays(&self) -> (u64, u64) {
        (self.pool.reused, self.pool.made)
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
        // An agent's last observation, when its horizon ends, is of the
        // step after its last: its own step is then the horizon.
        high[Layout::STEP] = f64::from(pop.horizon());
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
        if let Some(kept) = &self.kept {
            kept.check(py)?;
        }
        self.ward.reset(trial);
        self.solutions.fill_with(|| None);
        let obs = PyDict::new(py);
        let infos = PyDict::new(py);
        self.acting.clear();
        for i in 0..self.ward.n_patients() {
            if self.ward.present(i) {
                self.acting.push(i);
                let o = match &self.kept {
                    Some(kept) => {
                        kept.write(py, &self.ward, &[i], &mut self.buf)?;
                        kept.rows[i].bind(py).clone()
                    }
                    None => {
                        let ward = &self.ward;
                        self.pool.give(py, i, |o| ward.observe(i, o)).clone()
                    }
                };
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
        if let Some(kept) = &self.kept {
            kept.check(py)?;
        }
        let n = self.ward.n_patients();
        let m = self.ward.layout().m;
        self.bids.clear();
        let array_type = array_type(py);
        let mut cursor = 0;
        let size = actions.len();
        self.given.fill(false);
        for (key, action) in Items::of(actions) {
            let name = key
                .cast::<PyString>()
                .map_err(|_| msg(format!("actions: the key {key} is not an agent's name")))?;
            // The env hands out its own name objects: most keys are them.
            let i = match self.by_pointer(name, &mut cursor) {
                Some(i) => i,
                None => {
                    let name = name.to_str()?;
                    agent_index(name, n)
                        .ok_or_else(|| msg(format!("actions: no agent is named {name:?}")))?
                }
            };
            // Two keys for one patient (a str subclass hashing its own way,
            // or Python code that swapped agents meanwhile) would bid twice.
            if std::mem::replace(&mut self.given[i], true) {
                return Err(msg(format!(
                    "actions: {} is given an action more than once",
                    agent_name(i)
                )));
            }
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
                Ok(d) => self.bid_and_amount(d)?,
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
            extract_flags(&flags, m, array_type, &mut self.flags)?;
            extract_amounts(&amounts, m, array_type, &mut self.amounts)?;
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
        if actions.len() != size {
            return Err(msg(format!(
                "actions: the dict changed size while it was read ({size} to {})",
                actions.len()
            )));
        }
        // The step first: a step refused (an amount not finite) leaves the
        // ward, and who takes part in it, as they were.
        self.ward
            .step(&self.bids)
            .map_err(|e| msg(format!("actions: {e}")))?;
        let acting = std::mem::take(&mut self.acting);
        for &i in &acting {
            self.acted[i] = true;
        }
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
        // Each dict starts as a copy of its template, every reporting
        // agent already in it: what is set below is only what differs
        // (every observation and info, a reward that is not zero, an end).
        let (flags, zeros, views) = self.templates(py, &out)?;
        let (terms, truncs, infos) = (flags.copy()?, flags.copy()?, flags.copy()?);
        let rewards = zeros.copy()?;
        // Kept arrays are written where they are and the dict of them
        // copied whole; otherwise each agent is given an array by the pool.
        let (obs, pooled) = match (&self.kept, views) {
            (Some(kept), Some(views)) => {
                kept.write(py, &self.ward, &out, &mut self.buf)?;
                (views.copy()?, false)
            }
            _ => (flags.copy()?, true),
        };
        let granted_key = self.granted_key.bind(py);
        let zero = 0.0f64.to_bits();
        for (j, &i) in out.iter().enumerate() {
            let name = self.names[i].bind(py);
            if pooled {
                let ward = &self.ward;
                let o = self.pool.give(py, i, |o| ward.observe(i, o));
                put(&obs, name.as_any(), o.as_any())?;
            }
            if j < took_part {
                let reward = self.ward.reward(i);
                if reward.to_bits() != zero {
                    put(
                        &rewards,
                        name.as_any(),
                        pyo3::types::PyFloat::new(py, reward).as_any(),
                    )?;
                }
                if self.ward.discharged(i) {
                    terms.set_item(name, true)?;
                } else if self.ward.ended(i) {
                    truncs.set_item(name, true)?;
                }
                // Empty unless something was granted: an item costs a
                // table of its own, and most agents are granted nothing.
                let info = PyDict::new(py);
                if let Some(r) = self.ward.granted(i) {
                    info.set_item(granted_key, r)?;
                }
                put(&infos, name.as_any(), info.as_any())?;
            } else {
                put(&infos, name.as_any(), PyDict::new(py).as_any())?;
            }
        }
        self.out = out;
        let agents = self.present_names(py);
        Ok((obs, rewards, terms, truncs, infos, agents))
    }

    /// Every patient's observation (`N x L`, a row per patient) and who
    /// takes part in the step under way (`N`).
    fn observe_batch<'py>(&mut self, py: Python<'py>) -> PyResult<BatchObs<'py>> {
        let n = self.ward.n_patients();
        let everyone: Vec<usize> = (0..n).collect();
        let present: Vec<bool> = (0..n).map(|i| self.ward.present(i)).collect();
        Ok((
            self.observations(py, &everyone),
            PyArray1::from_slice(py, &present),
        ))
    }

    /// One step from arrays, for the whole ward at once: `bid` (`N x M`
    /// flags) and `amount` (`N x M`), a row per patient; the rows of
    /// patients not taking part are ignored. Returns `(observations,
    /// rewards, terminated, truncated, present)`: a row or entry per
    /// patient, the reward and ends of those that took part (0 and false
    /// for the others), `present` those taking part in the next step; and
    /// their names, for `WardEnv.agents`.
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
            PyArray1::from_slice(py, &rewards),
            PyArray1::from_slice(py, &terms),
            PyArray1::from_slice(py, &truncs),
            present,
            self.present_names(py),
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
    /// The templates of the agents `keys`, in that order: the last
    /// step's, as they are if they are the same agents, or moved to
    /// `keys` in place where [`Templates::shift`] can; new otherwise.
    #[allow(clippy::type_complexity)]
    fn templates<'py>(
        &mut self,
        py: Python<'py>,
        keys: &[usize],
    ) -> PyResult<(
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
        Option<Bound<'py, PyDict>>,
    )> {
        let rows = self.kept.as_ref().map(|k| &k.rows[..]);
        if let Some(t) = self.template.as_mut() {
            let fits = t.keys == keys
                || match t.shift(py, keys, &self.names, rows, &mut self.marks) {
                    Ok(moved) => moved,
                    // Half moved, they are no one's: made anew next time.
                    Err(e) => {
                        self.template = None;
                        return Err(e);
                    }
                };
            if fits {
                return Ok((
                    t.flags.bind(py).clone(),
                    t.zeros.bind(py).clone(),
                    t.views.as_ref().map(|v| v.bind(py).clone()),
                ));
            }
        }
        let (flags, zeros) = (PyDict::new(py), PyDict::new(py));
        let views = rows.map(|_| PyDict::new(py));
        let (no, zero) = (false.into_pyobject(py)?, 0.0f64.into_pyobject(py)?);
        for &i in keys {
            let name = self.names[i].bind(py).as_any();
            put(&flags, name, no.as_any())?;
            put(&zeros, name, zero.as_any())?;
            if let (Some(views), Some(rows)) = (&views, rows) {
                put(views, name, rows[i].bind(py).as_any())?;
            }
        }
        self.template = Some(Templates {
            keys: keys.to_vec(),
            entries: keys.len(),
            flags: flags.clone().unbind(),
            zeros: zeros.clone().unbind(),
            views: views.as_ref().map(|v| v.clone().unbind()),
        });
        Ok((flags, zeros, views))
    }

    /// The observations of `patients`, a row each of one new block.
    fn observations<'py>(&self, py: Python<'py>, patients: &[usize]) -> Bound<'py, PyArray2<f64>> {
        let len = self.ward.layout().len();
        // Zeroed here by one memset, cheaper than numpy's zeroing.
        // SAFETY: the block is new, C-ordered and ours alone (no other
        // reference to it exists yet), and set before it is read.
        let block = unsafe { PyArray2::<f64>::new(py, [patients.len(), len], false) };
        if len > 0 {
            // SAFETY: as above; zero bits are 0.0.
            let data = unsafe {
                std::ptr::write_bytes(block.data(), 0, patients.len() * len);
                std::slice::from_raw_parts_mut(block.data(), patients.len() * len)
            };
            for (&i, row) in patients.iter().zip(data.chunks_exact_mut(len)) {
                self.ward.observe(i, row);
            }
        }
        block
    }

    /// The patient whose name object `name` is, if it is one of ours:
    /// first the agent of the step at `cursor` (actions most often come
    /// in `agents`' order), then any; `cursor` moves past it.
    fn by_pointer(&self, name: &Bound<'_, PyString>, cursor: &mut usize) -> Option<usize> {
        let ptr = name.as_ptr();
        if let Some(&i) = self.acting.get(*cursor) {
            if self.names[i].as_ptr() == ptr {
                *cursor += 1;
                return Some(i);
            }
        }
        let i = self.by_ptr.get(&(ptr as usize)).copied()?;
        if let Ok(at) = self.acting.binary_search(&i) {
            *cursor = at + 1;
        }
        Some(i)
    }

    /// A dict action's "bid" and "amount". Python's literal keys are the
    /// interned strings ours are, so the items of a small dict are walked
    /// for them (two lookups cost more); a key not found so is looked up.
    #[allow(clippy::type_complexity)]
    fn bid_and_amount<'py>(
        &self,
        d: &Bound<'py, PyDict>,
    ) -> PyResult<(Option<Bound<'py, PyAny>>, Option<Bound<'py, PyAny>>)> {
        let py = d.py();
        let (bid_key, amount_key) = (self.bid_key.bind(py), self.amount_key.bind(py));
        let (mut flags, mut amounts) = (None, None);
        if d.len() <= 4 {
            for (k, v) in Items::of(d) {
                if k.is(bid_key) {
                    flags = Some(v);
                } else if k.is(amount_key) {
                    amounts = Some(v);
                }
                if flags.is_some() && amounts.is_some() {
                    break;
                }
            }
        }
        if flags.is_none() {
            flags = d.get_item(bid_key)?;
        }
        if amounts.is_none() {
            amounts = d.get_item(amount_key)?;
        }
        Ok((flags, amounts))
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

/// Row `j` of `block` (rows of `len`) as an array of its own, viewing the
/// block (which it keeps alive): one object, where a copy would allocate
/// its data too. `dtype` is float64's.
fn row_view<'py>(
    block: &Bound<'py, PyArray2<f64>>,
    j: usize,
    len: usize,
    dtype: &Bound<'py, numpy::PyArrayDescr>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    use numpy::npyffi::{self, npy_intp, PY_ARRAY_API};
    use numpy::PyArrayDescrMethods;
    let py = block.py();
    let mut dims = [len as npy_intp];
    // Given, numpy need not work them out.
    let mut strides = [std::mem::size_of::<f64>() as npy_intp];
    // SAFETY: row `j` is within the block (the caller's `j` < its rows),
    // which the new array holds a reference to (its base) for as long as
    // it lives; `NewFromDescr` steals the descriptor's reference and
    // `SetBaseObject` the block's.
    unsafe {
        let data = block.data().add(j * len);
        let ptr = PY_ARRAY_API.PyArray_NewFromDescr(
            py,
            array_type(py),
            dtype.clone().into_dtype_ptr(),
            1,
            dims.as_mut_ptr(),
            strides.as_mut_ptr(),
            data.cast(),
            npyffi::NPY_ARRAY_WRITEABLE,
            std::ptr::null_mut(),
        );
        if ptr.is_null() {
            return Err(PyErr::fetch(py));
        }
        let array = Bound::from_owned_ptr(py, ptr);
        if PY_ARRAY_API.PyArray_SetBaseObject(py, ptr.cast(), block.clone().into_any().into_ptr())
            < 0
        {
            return Err(PyErr::fetch(py));
        }
        Ok(array.cast_into_unchecked())
    }
}

/// The least a `ParallelEnv` step costs in this extension, for the
/// benchmark beside the ward: `steps` times, for `agents` agents, what
/// `WardCore.step` returns, made as it makes it, without stepping
/// anything or reading any action: the five dicts as copies of a
/// template of the agents' names, and per agent an observation from the
/// pool (zeros; the arrays of the step before last are free again, as in
/// the usual loop) in one dict, a reward in another and a new, empty info
/// dict in a third. Returns the CPU seconds of this thread per
/// agent-step.
#[pyfunction]
fn protocol_floor(py: Python<'_>, agents: usize, length: usize, steps: usize) -> PyResult<f64> {
    let names: Vec<_> = (0..agents)
        .map(|i| PyString::intern(py, &agent_name(i)))
        .collect();
    let template = PyDict::new(py);
    for name in &names {
        put(&template, name.as_any(), false.into_pyobject(py)?.as_any())?;
    }
    let mut pool = Pool::new(agents, length);
    let cpu = crate::bindings::thread_cpu_seconds();
    for _ in 0..steps {
        let [obs, rewards, terms, truncs, infos] = [(); 5].map(|_| template.copy());
        let (obs, rewards, infos) = (obs?, rewards?, infos?);
        std::hint::black_box((terms?, truncs?));
        for (j, name) in names.iter().enumerate() {
            let o = pool.give(py, j, |o| o.fill(0.0));
            put(&obs, name.as_any(), o.as_any())?;
            put(
                &rewards,
                name.as_any(),
                pyo3::types::PyFloat::new(py, 1.0).as_any(),
            )?;
            put(&infos, name.as_any(), PyDict::new(py).as_any())?;
        }
    }
    Ok((crate::bindings::thread_cpu_seconds() - cpu) / (agents * steps).max(1) as f64)
}

/// The module's ward classes and functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<WardCore>()?;
    m.add_function(wrap_pyfunction!(protocol_floor, m)?)?;
    Ok(())
}

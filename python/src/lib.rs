//! `aucmdp._aucmdp`, the extension module of the `aucmdp` Python package:
//! scenario files, population draws, patients' solved MDPs, the mechanisms,
//! the simulator's documents and the ward a PettingZoo environment steps.
//! The Python side (`python/aucmdp/`) adds the environment class and the
//! policies over it.
//!
//! # Layout
//!
//! - [`solution`]: a patient's solved MDP as dense arrays.
//! - [`ward`]: one trial step by step, the bids given from outside.
//! - [`ward_core`]: `WardCore`, the ward as the dicts and arrays of a
//!   PettingZoo `ParallelEnv`.
//! - [`recycle`]: the observation arrays `WardCore.step` gives, each
//!   written again only once nothing outside holds it.
//! - [`bindings`]: the other Python classes and functions; the
//!   command line's documents (`simulate`, `inspect`, `allocate`,
//!   `optimum`, `bound`) are `scenario::commands`', with its checks and its
//!   error messages.

mod bindings;
mod recycle;
mod solution;
mod ward;
mod ward_core;

use pyo3::prelude::*;

// The GIL guards every raw read and write of numpy arrays here (and the
// observation pool's test that it holds an array's one reference): on a
// free-threaded interpreter, the module asks for it.
#[pymodule(gil_used = true)]
fn _aucmdp(m: &Bound<'_, PyModule>) -> PyResult<()> {
    bindings::register(m)?;
    ward_core::register(m)
}

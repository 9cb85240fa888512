//! `scenario inspect`: one patient's drawn model and its solved MDP.

use super::flags::{input, population, SizeFlags};
use crate::output::report;
use crate::Scenario;
use anyhow::{bail, Result};
use serde_json::Value;
use std::path::Path;

/// What `scenario inspect` is given.
#[derive(Clone, Debug)]
pub struct Request<'a> {
    pub file: &'a Path,
    pub size: SizeFlags,
    pub draw: u32,
    /// The patient's index, below `--patients`.
    pub patient: u32,
}

/// The checks of `scenario inspect`, in its order, and its document.
pub fn document(request: &Request<'_>) -> Result<Value> {
    let Request {
        file,
        size,
        draw,
        patient,
    } = request;
    let scenario = Scenario::load(file)?;
    if *patient >= size.patients {
        bail!(input(format!(
            "--patient: {patient} is out of range for --patients {} (0..{})",
            size.patients, size.patients
        )));
    }
    let population = population(file, &scenario, size, *draw)?;
    Ok(report::inspect_json(&population, *patient as usize))
}

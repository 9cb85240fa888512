//! `scenario inspect`: one patient's drawn model and its solved MDP.

use super::{input, population, print_json, SizeArgs};
use anyhow::{bail, Result};
use scenario::{output::report, Scenario};
use std::path::PathBuf;

/// The command's flags.
#[derive(clap::Args, Debug)]
pub struct Args {
    pub file: PathBuf,
    #[command(flatten)]
    pub size: SizeArgs,
    #[arg(long)]
    pub draw: u32,
    /// The patient's index, below N.
    #[arg(long)]
    pub patient: u32,
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let Args {
        file,
        size,
        draw,
        patient,
        json,
    } = args;
    let (file, size) = (file.as_path(), &size);
    let scenario = Scenario::load(file)?;
    if patient >= size.patients {
        bail!(input(format!(
            "--patient: {patient} is out of range for --patients {} (0..{})",
            size.patients, size.patients
        )));
    }
    let population = population(file, &scenario, size, draw)?;
    let doc = report::inspect_json(&population, patient as usize);
    if json {
        print_json(&doc)
    } else {
        println!("{}", serde_json::to_string_pretty(&doc)?);
        Ok(())
    }
}

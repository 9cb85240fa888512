//! `scenario inspect`: one patient's drawn model and its solved MDP.

use super::{print_json, SizeArgs};
use anyhow::Result;
use scenario::commands::inspect;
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
    let doc = inspect::document(&inspect::Request {
        file: &args.file,
        size: args.size.flags(),
        draw: args.draw,
        patient: args.patient,
    })?;
    if args.json {
        print_json(&doc)
    } else {
        println!("{}", serde_json::to_string_pretty(&doc)?);
        Ok(())
    }
}

//! `scenario allocate`: one step allocated from an explicit bid matrix.

use super::print_json;
use anyhow::Result;
use scenario::commands::allocate;
use std::path::PathBuf;

/// The command's flags.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The mechanism, by name.
    #[arg(long)]
    pub mechanism: String,
    /// `{"bids": [[7, 8, 9, 10], [1, 3, null, 7], ...]}`: rows are
    /// patients in arrival order, columns resources, null for no bid.
    pub file: PathBuf,
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let allocation = allocate::run(&allocate::Request {
        mechanism: &args.mechanism,
        matrix: allocate::Matrix::File(&args.file),
    })?;
    if args.json {
        return print_json(&allocation.document());
    }
    print!("{}", allocation.text());
    Ok(())
}

//! `scenario allocate`: one step allocated from an explicit bid matrix.

use super::{input, method, print_json};
use anyhow::{bail, Result};
use auctioneer::{Allocator, Mechanism};
use scenario::config::bids::BidMatrix;
use scenario::Method;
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
    let Args {
        mechanism,
        file,
        json,
    } = args;
    let (mechanism, file) = (mechanism.as_str(), file.as_path());
    let Method::Auction(mechanism) = method(mechanism)? else {
        bail!(input(
            "--mechanism: uct plans over the joint state of a population and cannot allocate from a bid matrix"
        ));
    };
    let matrix = BidMatrix::load(file)?;
    let attributes = match (&matrix.attributes, mechanism) {
        (Some(a), _) => a.clone(),
        (None, Mechanism::SickestFirst) => bail!(input(format!(
            "{}: sickest-first needs an `attributes` list with each patient's health and criticality",
            file.display()
        ))),
        (None, _) => (0..matrix.n_patients as u32)
            .map(|i| protocol::PublicAttributes {
                arrival: i,
                health: protocol::Health::Sick,
                criticality: 1.0,
            })
            .collect(),
    };
    let grants = Allocator::new()
        .allocate(
            mechanism,
            matrix.n_patients,
            matrix.n_resources,
            &matrix.bids,
            &attributes,
        )
        .map_err(|e| input(format!("{}: {e}", file.display())))?
        .to_vec();
    let amount = |g: &protocol::Grant| matrix.amount(g.patient, g.resource).unwrap_or(0.0);
    let total: f64 = grants.iter().map(amount).sum();
    if json {
        let assignment: Vec<_> = grants
            .iter()
            .map(|g| serde_json::json!({"patient": g.patient, "resource": g.resource, "amount": amount(g)}))
            .collect();
        return print_json(&serde_json::json!({
            "mechanism": mechanism.name(),
            "assignment": assignment,
            "total": total,
        }));
    }
    println!("{mechanism}:");
    for g in &grants {
        println!(
            "  patient {} -> resource {} ({})",
            g.patient,
            g.resource,
            amount(g)
        );
    }
    println!("total {total}");
    Ok(())
}

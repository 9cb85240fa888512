//! `scenario allocate`: one step allocated from an explicit bid matrix.

use super::flags::{input, method};
use crate::config::bids::BidMatrix;
use crate::Method;
use anyhow::{bail, Result};
use auctioneer::{Allocator, Mechanism};
use protocol::{Grant, Health, PublicAttributes};
use serde_json::Value;
use std::path::Path;

/// Where the bid matrix comes from.
#[derive(Clone, Copy, Debug)]
pub enum Matrix<'a> {
    /// A JSON file.
    File(&'a Path),
    /// JSON text; `name` stands for the file in errors.
    Text { text: &'a str, name: &'a Path },
}

/// What `scenario allocate` is given.
#[derive(Clone, Copy, Debug)]
pub struct Request<'a> {
    pub mechanism: &'a str,
    pub matrix: Matrix<'a>,
}

/// One step's allocation: each grant with the amount bid for it.
#[derive(Clone, Debug)]
pub struct Allocation {
    pub mechanism: Mechanism,
    pub grants: Vec<(Grant, f64)>,
    pub total: f64,
}

impl Allocation {
    /// `scenario allocate --json`'s document.
    pub fn document(&self) -> Value {
        let assignment: Vec<_> = self
            .grants
            .iter()
            .map(|(g, amount)| serde_json::json!({"patient": g.patient, "resource": g.resource, "amount": amount}))
            .collect();
        serde_json::json!({
            "mechanism": self.mechanism.name(),
            "assignment": assignment,
            "total": self.total,
        })
    }

    /// `scenario allocate`'s text.
    pub fn text(&self) -> String {
        let mut out = format!("{}:\n", self.mechanism);
        for (g, amount) in &self.grants {
            out.push_str(&format!(
                "  patient {} -> resource {} ({amount})\n",
                g.patient, g.resource
            ));
        }
        out.push_str(&format!("total {}\n", self.total));
        out
    }
}

/// The checks of `scenario allocate`, in its order (the mechanism before
/// the file), and the allocation.
pub fn run(request: &Request<'_>) -> Result<Allocation> {
    let Method::Auction(mechanism) = method(request.mechanism)? else {
        bail!(input(
            "--mechanism: uct plans over the joint state of a population and cannot allocate from a bid matrix"
        ));
    };
    let (matrix, file) = match request.matrix {
        Matrix::File(file) => (BidMatrix::load(file)?, file),
        Matrix::Text { text, name } => (BidMatrix::parse(text, name)?, name),
    };
    let attributes = match (&matrix.attributes, mechanism) {
        (Some(a), _) => a.clone(),
        (None, Mechanism::SickestFirst) => bail!(input(format!(
            "{}: sickest-first needs an `attributes` list with each patient's health and criticality",
            file.display()
        ))),
        (None, _) => (0..matrix.n_patients as u32)
            .map(|i| PublicAttributes {
                arrival: i,
                health: Health::Sick,
                criticality: 1.0,
            })
            .collect(),
    };
    let grants: Vec<(Grant, f64)> = Allocator::new()
        .allocate(
            mechanism,
            matrix.n_patients,
            matrix.n_resources,
            &matrix.bids,
            &attributes,
        )
        .map_err(|e| input(format!("{}: {e}", file.display())))?
        .iter()
        .map(|g| (*g, matrix.amount(g.patient, g.resource).unwrap_or(0.0)))
        .collect();
    let total: f64 = grants.iter().map(|(_, amount)| amount).sum();
    Ok(Allocation {
        mechanism,
        grants,
        total,
    })
}

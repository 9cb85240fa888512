//! The rules of one step that every evaluation of a mechanism shares: the
//! simulator, the exact evaluation and UCT's model of the ward call these,
//! so that the policy each evaluates is the same.

use crate::world::population::Population;
use agent::model::PatientModel;
use agent::priced::PricedProblem;
use agent::{Patient, Policy, Request};
use protocol::prices::{PriceSettings, Prices, Tatonnement};
use protocol::{Bid, PublicAttributes};

/// The free copies of every resource at step `t` (docs/model.md
/// "Resources: copies and durations"): its copies, less those held by
/// patients taking part whose use goes on through this step.
pub fn free_copies(
    copies: &[u32],
    models: &[PatientModel],
    horizon: u32,
    patients: &[Patient],
    t: u32,
    free: &mut Vec<u32>,
) {
    free.clear();
    free.extend_from_slice(copies);
    for (p, model) in patients.iter().zip(models) {
        if !p.present(t, horizon) {
            continue;
        }
        if let Some(r) = p.holding(model) {
            if let Some(slot) = free.get_mut(r as usize) {
                *slot = slot.saturating_sub(1);
            }
        }
    }
}

/// The step's bids under `mechanism`: each active patient's regret or value
/// bid when positive, or, for the heuristics, every active patient with an
/// eligible resource (amount 0, unread); and every patient's public
/// attributes. The exact MMDP evaluation calls this too, so the policy it
/// evaluates is the simulator's.
pub fn collect_bids(
    mechanism: auctioneer::Mechanism,
    t: u32,
    patients: &[Patient],
    population: &Population,
    bids: &mut Vec<Bid>,
    attributes: &mut Vec<PublicAttributes>,
) {
    collect_bids_with(
        mechanism,
        t,
        patients,
        population,
        &|i| &population.policies[i],
        bids,
        attributes,
    );
}

/// [`collect_bids`] with each patient's policy from `policy(i)` (a
/// learning patient's own, `beliefs = "learned"`).
pub fn collect_bids_with<'a>(
    mechanism: auctioneer::Mechanism,
    t: u32,
    patients: &[Patient],
    population: &Population,
    policy: &dyn Fn(usize) -> &'a Policy,
    bids: &mut Vec<Bid>,
    attributes: &mut Vec<PublicAttributes>,
) {
    bids.clear();
    attributes.clear();
    let request = if mechanism.uses_attributes() {
        Request::Eligibility
    } else {
        Request::Bid(mechanism.bid_kind())
    };
    for (p, model) in patients.iter().zip(&population.patients) {
        attributes.push(p.attributes(model));
        bids.extend(p.request(model, policy(p.id as usize), request, t));
    }
}

/// The prices of a solve at the run's step `t` (`beliefs = "priced"`,
/// docs/model.md "Priced beliefs"): the tâtonnement of
/// `protocol::prices` over steps `t..run_steps`, each round asking every
/// patient, in patient order, for its expected uses from its state now
/// (`agent::priced::PricedProblem::demand_at`), starting from the last
/// solve's prices `previous` if there was one. A networked auctioneer
/// runs the same rounds with the same rule, its patients answering with
/// the same function.
pub fn find_prices(
    settings: &PriceSettings,
    problems: &[PricedProblem],
    patients: &[Patient],
    t: u32,
    run_steps: u32,
    copies: &[u32],
    previous: Option<&Prices>,
) -> Prices {
    let mut tatonnement = Tatonnement::new(*settings, t, run_steps.saturating_sub(t), copies);
    if let Some(previous) = previous {
        tatonnement = tatonnement.starting_from(previous);
    }
    while !tatonnement.done() {
        for (problem, patient) in problems.iter().zip(patients) {
            let demand = problem.demand_at(patient, t, tatonnement.prices());
            tatonnement.add(&demand);
        }
        tatonnement.end_round();
    }
    tatonnement.result()
}

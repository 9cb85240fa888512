//! A patient's move in a round: what it answers to the auctioneer's
//! announcement. Every agent process follows this rule ([`answer`]), and the
//! auctioneer's round tests run it as the honest agent.

use crate::model::PatientModel;
use crate::patient::{Patient, Request};
use crate::solver::Policy;
use protocol::round::best_free_bid;
use protocol::wire::{Announce, Answer, Ask};
use protocol::{Bid, PatientId, PublicAttributes};

/// The patient's answer to one announcement: what it holds for the round's
/// ask (its bid, or its eligible resource and public attributes), through
/// [`answer_round`].
pub fn answer(
    patient: &Patient,
    model: &PatientModel,
    policy: &Policy,
    announce: &Announce,
) -> Answer {
    let t = announce.step;
    let (held, attributes): (Vec<Bid>, _) = match announce.ask {
        Ask::Single(kind) | Ask::Iterative(kind) => (
            patient
                .request(model, policy, Request::Bid(kind), t)
                .collect(),
            None,
        ),
        // The heuristics serve every eligible patient: the "bid" only
        // declares the eligible resource, exactly as the simulator does.
        Ask::Attributes => (
            patient
                .request(model, policy, Request::Eligibility, t)
                .collect(),
            Some(patient.attributes(model)),
        ),
    };
    answer_round(patient.id, &held, attributes, announce)
}

/// An agent's answer to `announce`, given what it holds for the round's
/// ask: its bids (`Ask::Single`, `Ask::Iterative`) or its declared
/// eligible resource and public attributes (`Ask::Attributes`).
///
/// An iterative round takes the best bid on a free resource
/// ([`best_free_bid`], the rule the in-process mechanism plays for every
/// bidder), and says whether other bids on free resources remain (`more`);
/// a single round takes every bid; an attributes round takes the
/// declaration as it is.
pub fn answer_round(
    patient: PatientId,
    held: &[Bid],
    attributes: Option<PublicAttributes>,
    announce: &Announce,
) -> Answer {
    let mut out = Answer {
        step: announce.step,
        round: announce.round,
        patient,
        bids: Vec::new(),
        more: false,
        attributes: None,
    };
    match announce.ask {
        Ask::Iterative(_) => {
            let free = |r| announce.free.contains(&r);
            let best = best_free_bid(held, free);
            out.more = held
                .iter()
                .any(|b| free(b.resource) && Some(b.resource) != best.map(|x| x.resource));
            out.bids.extend(best);
        }
        Ask::Single(_) => out.bids.extend_from_slice(held),
        Ask::Attributes => {
            out.bids.extend_from_slice(held);
            out.attributes = attributes;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::BidKind;

    fn announce(ask: Ask, free: Vec<u32>) -> Announce {
        Announce {
            step: 4,
            round: 1,
            ask,
            free,
            granted: Vec::new(),
        }
    }

    #[test]
    fn each_ask_takes_its_shape_of_answer() {
        let b = |resource, amount| Bid {
            patient: 2,
            resource,
            amount,
        };
        let held = [b(0, 1.0), b(1, 3.0), b(2, 2.0)];
        let it = answer_round(
            2,
            &held,
            None,
            &announce(Ask::Iterative(BidKind::Regret), vec![0, 2]),
        );
        assert_eq!((it.step, it.round, it.patient), (4, 1, 2));
        assert_eq!(it.bids, vec![b(2, 2.0)]);
        assert!(it.more, "the bid on free resource 0 remains");
        let last = answer_round(
            2,
            &held,
            None,
            &announce(Ask::Iterative(BidKind::Regret), vec![1]),
        );
        assert_eq!((last.bids, last.more), (vec![b(1, 3.0)], false));
        let single = answer_round(
            2,
            &held,
            None,
            &announce(Ask::Single(BidKind::Value), vec![]),
        );
        assert_eq!(single.bids, held.to_vec());
        let attr = PublicAttributes {
            arrival: 2,
            health: protocol::Health::Critical,
            criticality: 2.0,
        };
        let a = answer_round(
            2,
            &held[..1],
            Some(attr),
            &announce(Ask::Attributes, vec![0]),
        );
        assert_eq!((a.bids, a.attributes), (vec![b(0, 1.0)], Some(attr)));
    }
}

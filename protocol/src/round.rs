//! The rule of an iterative round that both sides of the wire follow: what
//! a bidder submits when it holds several bids and only some resources are
//! still free. The in-process mechanism (`auctioneer::Allocator`) plays it
//! for every bidder, and a patient's own process (`agent::answer`) plays it
//! for itself, so the rounds on the wire are the rounds in process.

use crate::{Bid, ResourceId};

/// A bidder's move in a round: among its bids, the highest amount on a
/// resource that is still free, ties to the smaller resource id.
pub fn best_free_bid<'a>(
    bids: impl IntoIterator<Item = &'a Bid>,
    is_free: impl Fn(ResourceId) -> bool,
) -> Option<Bid> {
    let mut best: Option<Bid> = None;
    for bid in bids {
        if !is_free(bid.resource) {
            continue;
        }
        let better = match best {
            None => true,
            Some(b) => {
                bid.amount > b.amount || (bid.amount == b.amount && bid.resource < b.resource)
            }
        };
        if better {
            best = Some(*bid);
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_best_free_bid_skips_taken_resources_and_breaks_ties_by_id() {
        let b = |resource, amount| Bid {
            patient: 0,
            resource,
            amount,
        };
        let bids = [b(2, 5.0), b(0, 3.0), b(1, 3.0), b(3, 9.0)];
        assert_eq!(best_free_bid(&bids, |r| r != 3), Some(b(2, 5.0)));
        assert_eq!(best_free_bid(&bids, |r| r < 2), Some(b(0, 3.0)));
        assert_eq!(best_free_bid(&bids, |_| false), None);
    }
}

//! A learning patient (`beliefs = "learned"`, [`crate::belief`]): its
//! belief table from the run's market totals, and the policy solved again
//! whenever the quantised table moves, so that its policy at step `t` is a
//! function of the totals through step `t - 1` alone.

use crate::belief::ObtentionTable;
use crate::model::PatientModel;
use crate::solver::Policy;
use protocol::market::MarketTotals;

/// A learning patient's belief and the policy solved for it. It starts
/// from the model's own belief, whose policy the caller holds (the
/// simulator shares one per draw), and keeps a policy of its own once the
/// belief has moved.
#[derive(Clone, Debug)]
pub struct Learner {
    table: ObtentionTable,
    solved: Option<Policy>,
    solves: u32,
}

impl Learner {
    /// The run's start: the model's own belief.
    pub fn new(model: &PatientModel) -> Learner {
        Learner {
            table: ObtentionTable::of_model(model),
            solved: None,
            solves: 0,
        }
    }

    /// The policy for the current belief: `base` (the model's own policy)
    /// until the belief first moves.
    pub fn policy<'a>(&'a self, base: &'a Policy) -> &'a Policy {
        self.solved.as_ref().unwrap_or(base)
    }

    pub fn table(&self) -> &ObtentionTable {
        &self.table
    }

    /// How many times the belief moved enough to solve the MDP again.
    pub fn solves(&self) -> u32 {
        self.solves
    }

    /// Takes in the run's totals; solves again (for `horizon` steps) if the
    /// quantised table moved. Returns whether it did.
    pub fn observe(&mut self, model: &PatientModel, horizon: u32, totals: &MarketTotals) -> bool {
        let table = ObtentionTable::learned(model, totals);
        if table == self.table {
            return false;
        }
        self.solved = Some(Policy::solve_with(model, horizon, &table));
        self.table = table;
        self.solves += 1;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::tests::model;
    use crate::model::ResourceState;
    use protocol::{BidKind, Health};

    #[test]
    fn the_models_table_gives_the_models_policy_bit_for_bit() {
        let m = model();
        let a = Policy::solve(&m, 12);
        let b = Policy::solve_with(&m, 12, &ObtentionTable::of_model(&m));
        for t in 0..12 {
            for h in Health::ALL {
                for s in ResourceState::all(2) {
                    assert_eq!(a.value(t, h, s).to_bits(), b.value(t, h, s).to_bits());
                    assert_eq!(
                        a.bid(BidKind::Regret, t, h, s).map(f64::to_bits),
                        b.bid(BidKind::Regret, t, h, s).map(f64::to_bits)
                    );
                }
            }
        }
    }

    #[test]
    fn a_learner_solves_again_only_when_the_grid_value_moves() {
        let m = model();
        let paper = Policy::solve(&m, 8);
        let mut l = Learner::new(&m);
        let mut totals = MarketTotals::new(3);
        assert!(!l.observe(&m, 8, &totals));
        assert!(std::ptr::eq(l.policy(&paper), &paper));
        totals.bids[2] = 1000;
        totals.grants[2] = 100;
        assert!(l.observe(&m, 8, &totals));
        // One more bid moves the posterior by far less than the grid.
        totals.bids[2] = 1001;
        assert!(!l.observe(&m, 8, &totals));
        assert_eq!(l.solves(), 1);
        // The policy is the one solved for the current table.
        let fresh = Policy::solve_with(&m, 8, l.table());
        let s = ResourceState::START;
        assert_eq!(
            l.policy(&paper).bid(BidKind::Regret, 0, Health::Sick, s),
            fresh.bid(BidKind::Regret, 0, Health::Sick, s)
        );
        // A lower belief of obtaining later makes waiting worse: a larger
        // regret now.
        assert!(
            l.policy(&paper)
                .regret(0, Health::Sick, s)
                .expect("eligible")
                > paper.regret(0, Health::Sick, s).expect("eligible")
        );
    }
}

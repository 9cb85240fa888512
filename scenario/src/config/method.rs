//! The methods a scenario can compare: the bid mechanisms of the
//! `auctioneer` crate, and UCT, the centralised planner that reads the joint
//! state. The runner and the command line treat every method the same way.

use auctioneer::Mechanism;

/// A way of deciding each step's allocation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Method {
    /// A mechanism over the agents' bids (or public attributes).
    Auction(Mechanism),
    /// UCT over the full multiagent MDP (`crate::planners::uct`), with the scenario's
    /// `[uct]` settings.
    Uct,
}

impl Method {
    /// Every method, in the order tables list them.
    pub fn all() -> Vec<Method> {
        Mechanism::ALL
            .into_iter()
            .map(Method::Auction)
            .chain([Method::Uct])
            .collect()
    }

    pub fn names() -> Vec<&'static str> {
        Method::all().into_iter().map(Method::name).collect()
    }

    pub fn name(self) -> &'static str {
        match self {
            Method::Auction(m) => m.name(),
            Method::Uct => "uct",
        }
    }

    pub fn from_name(name: &str) -> Option<Method> {
        Method::all().into_iter().find(|m| m.name() == name)
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

//! The centralised side: the full multiagent MDP as a generative model
//! ([`mmdp`]), UCT over it ([`uct`]), exact dynamic programming over the
//! joint state ([`optimum`]) and the Lagrangian upper bound on the optimum
//! ([`bound`]).

pub mod bound;
pub mod mmdp;
pub mod optimum;
pub mod uct;

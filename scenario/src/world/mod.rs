//! The ward's world: population draws from the priors, each from its own
//! seeded stream ([`seed`], [`prior`], [`population`]), a resolved trial
//! ([`trial`]), the classes of resource states ([`classes`]), the rules
//! of one step every evaluation shares ([`step`]) and what the patients
//! plan with as a trial goes on ([`beliefs`]).

pub mod beliefs;
pub mod classes;
pub mod population;
pub mod prior;
pub mod seed;
pub mod step;
pub mod trial;

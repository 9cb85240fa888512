//! The ward's world: population draws from the priors, each from its own
//! seeded stream ([`seed`], [`prior`], [`population`]), a resolved trial
//! ([`trial`]), the classes of resource states ([`classes`]) and the rules
//! of one step every evaluation shares ([`step`]).

pub mod classes;
pub mod population;
pub mod prior;
pub mod seed;
pub mod step;
pub mod trial;

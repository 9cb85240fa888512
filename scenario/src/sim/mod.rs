//! Running the model: the ground-truth simulator ([`simulate`]), the
//! calibrated beliefs' fixed point ([`calibrate`]), the sweep runner
//! ([`experiment`]), the paired statistics ([`paired`]) and what a run will
//! need in memory ([`budget`]).

pub mod budget;
pub mod calibrate;
pub mod experiment;
pub mod paired;
pub mod simulate;

#[cfg(test)]
mod against_exact;

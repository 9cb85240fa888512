//! Running the model: the ground-truth simulator ([`simulate`]), the
//! calibrated beliefs' fixed point ([`calibrate`]), the sweep runner
//! ([`experiment`]), the paired statistics ([`paired`]), what a run will
//! need in memory and time ([`budget`]) and which cells each shard of a
//! sweep runs ([`shard`]).

pub mod budget;
pub mod calibrate;
pub mod experiment;
pub mod paired;
pub mod shard;
pub mod simulate;

#[cfg(test)]
mod against_exact;

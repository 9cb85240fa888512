//! Seed derivation: every random stream of a run from the scenario seed.
//!
//! Each stream is a ChaCha8 generator whose 64-bit seed is derived from the
//! scenario seed, a [`Domain`] tag and the stream's coordinates by folding
//! them through the SplitMix64 finaliser (see [`derive`]). Because a stream
//! depends only on its coordinates, each stream can be rebuilt alone: a
//! patient's model from `(seed, point, draw, patient)` and its health stream
//! from `(seed, point, draw, trial, patient)`, without anybody else's. Only
//! the experimenter's side derives them (`scenario deploy` writes their
//! outputs into each patient's card, never a seed). The order in which
//! streams are created or consumed, and the number of threads, change
//! nothing.
//!
//! The coordinates of a sweep point ([`Point`]) are part of every key, so two
//! points of a sweep (say `N = 3` and `N = 4`) draw independent populations.

use crate::config::Point;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a stream is for. Its value is part of the derivation: never reorder.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Domain {
    /// The `D` condition profiles of a draw: key `(point, draw)`.
    Conditions = 1,
    /// One patient's private model: key `(point, draw, patient)`.
    Patient = 2,
    /// One patient's health uniforms in one trial: key `(point, draw, trial,
    /// patient)`.
    Health = 3,
    /// A centralised planner's own randomness (UCT rollouts): key `(point,
    /// draw, trial, step)`.
    Planner = 4,
    /// The resamples of `scenario run`'s paired bootstrap: key `(point)`.
    Bootstrap = 5,
    /// A condition's partial-order pathway (`[ward] precedence`): key
    /// `(point, draw, condition)`.
    Precedence = 6,
    /// The patients' arrival steps (`[arrivals] rate`): key `(point,
    /// draw)`.
    Arrivals = 7,
}

/// The words of a sweep point's coordinates that every key folds in.
fn words(point: Point) -> [u64; 4] {
    [
        u64::from(point.patients),
        u64::from(point.resources),
        u64::from(point.conditions),
        u64::from(point.pathway_length),
    ]
}

/// SplitMix64's output function: a bijective 64-bit mixer.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Folds `seed`, the domain and `words` into one 64-bit stream seed:
/// `h = mix64(seed ^ mix64(domain))`, then `h = mix64(h ^ w)` for each word
/// in order.
pub fn derive(seed: u64, domain: Domain, words: &[u64]) -> u64 {
    let mut h = mix64(seed ^ mix64(domain as u64));
    for &w in words {
        h = mix64(h ^ w);
    }
    h
}

fn rng(seed: u64, domain: Domain, words: &[u64]) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive(seed, domain, words))
}

/// The stream that draws a population's condition profiles.
pub fn conditions_rng(seed: u64, point: Point, draw: u32) -> ChaCha8Rng {
    let [a, b, c, d] = words(point);
    rng(seed, Domain::Conditions, &[a, b, c, d, u64::from(draw)])
}

/// The stream that draws one condition's partial-order pathway.
pub fn precedence_rng(seed: u64, point: Point, draw: u32, condition: u32) -> ChaCha8Rng {
    let [a, b, c, d] = words(point);
    rng(
        seed,
        Domain::Precedence,
        &[a, b, c, d, u64::from(draw), u64::from(condition)],
    )
}

/// The stream that draws a population's arrival steps.
pub fn arrivals_rng(seed: u64, point: Point, draw: u32) -> ChaCha8Rng {
    let [a, b, c, d] = words(point);
    rng(seed, Domain::Arrivals, &[a, b, c, d, u64::from(draw)])
}

/// The stream that draws one patient's condition and private model.
pub fn patient_rng(seed: u64, point: Point, draw: u32, patient: u32) -> ChaCha8Rng {
    let [a, b, c, d] = words(point);
    rng(
        seed,
        Domain::Patient,
        &[a, b, c, d, u64::from(draw), u64::from(patient)],
    )
}

/// The stream of one patient's health uniforms in one trial: one `f64` in
/// `[0, 1)` per step, drawn whether or not the patient is still active.
pub fn health_rng(seed: u64, point: Point, draw: u32, trial: u32, patient: u32) -> ChaCha8Rng {
    let [a, b, c, d] = words(point);
    rng(
        seed,
        Domain::Health,
        &[
            a,
            b,
            c,
            d,
            u64::from(draw),
            u64::from(trial),
            u64::from(patient),
        ],
    )
}

/// The first `steps` uniforms of [`health_rng`]: exactly the numbers the
/// simulator draws for this patient, step by step, in this trial. A patient
/// card carries them instead of the stream, so that it holds no seed.
pub fn health_uniforms(
    seed: u64,
    point: Point,
    draw: u32,
    trial: u32,
    patient: u32,
    steps: u32,
) -> Vec<f64> {
    use rand::Rng;
    let mut rng = health_rng(seed, point, draw, trial, patient);
    (0..steps).map(|_| rng.random::<f64>()).collect()
}

/// The seed of a centralised planner's own randomness for one decision
/// (UCT's rollouts at one step of one trial).
pub fn planner_seed(seed: u64, point: Point, draw: u32, trial: u32, step: u32) -> u64 {
    let [a, b, c, d] = words(point);
    derive(
        seed,
        Domain::Planner,
        &[
            a,
            b,
            c,
            d,
            u64::from(draw),
            u64::from(trial),
            u64::from(step),
        ],
    )
}

/// The stream of one sweep point's bootstrap resamples (`scenario run`'s
/// paired differences): every method at the point is resampled from the same
/// stream, so the resamples do not depend on which method is compared or on
/// how the work is split across threads.
pub fn bootstrap_rng(seed: u64, point: Point) -> ChaCha8Rng {
    let [a, b, c, d] = words(point);
    rng(seed, Domain::Bootstrap, &[a, b, c, d])
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    const POINT: Point = Point {
        patients: 4,
        resources: 4,
        conditions: 4,
        pathway_length: 4,
    };

    #[test]
    fn streams_depend_on_every_coordinate() {
        let base = derive(7, Domain::Health, &[1, 2, 3]);
        assert_eq!(base, derive(7, Domain::Health, &[1, 2, 3]));
        assert_ne!(base, derive(8, Domain::Health, &[1, 2, 3]));
        assert_ne!(base, derive(7, Domain::Patient, &[1, 2, 3]));
        assert_ne!(base, derive(7, Domain::Health, &[1, 2, 4]));
        assert_ne!(base, derive(7, Domain::Health, &[2, 1, 3]));
    }

    #[test]
    fn a_stream_is_rebuilt_identically() {
        let mut a = health_rng(11, POINT, 2, 3, 1);
        let mut b = health_rng(11, POINT, 2, 3, 1);
        for _ in 0..100 {
            assert_eq!(a.random::<f64>().to_bits(), b.random::<f64>().to_bits());
        }
        let mut other = health_rng(11, POINT, 2, 3, 2);
        assert_ne!(
            health_rng(11, POINT, 2, 3, 1).random::<u64>(),
            other.random::<u64>()
        );
    }

    /// Guards the documented derivation: changing it silently would change
    /// every published result.
    #[test]
    fn derivation_is_pinned() {
        assert_eq!(mix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(
            derive(0, Domain::Conditions, &[]),
            mix64(mix64(Domain::Conditions as u64))
        );
    }
}

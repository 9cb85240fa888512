//! Paired differences between methods, with a bootstrap confidence interval.
//!
//! Every method of a draw runs on the same population and, trial by trial,
//! on the same health randomness (trial `t` of method A and trial `t` of
//! method B read the same uniforms), so the difference between two methods
//! is best measured pair by pair: trial `t` of A against trial `t` of the
//! reference. The mean ± std over draws that the tables also print mixes the
//! populations' spread into each method's bar, which hides a difference that
//! every draw agrees on.
//!
//! # The estimate
//!
//! For draw `j`, with `n_j` the trials both methods ran (`0..n_j`: UCT may
//! run fewer, `[uct] trials`; only the common indices are paired), the
//! draw's paired difference is `d_j = (1 / n_j) sum_t (A_jt - R_jt)`, where
//! `A_jt` and `R_jt` are trial `t`'s average reward per patient. The
//! estimate is the mean over the `J` draws, `diff = (1 / J) sum_j d_j`. When
//! both methods ran every trial this is the difference of the two means up
//! to rounding; for UCT it is over UCT's trials only.
//!
//! # The interval
//!
//! A two-stage (nested) bootstrap that follows the design, draws as the unit
//! and trials within them: each of [`RESAMPLES`] resamples picks `J` draws
//! with replacement and, within each picked draw, `n_j` of its trial
//! differences with replacement, and computes the same mean of means. The
//! interval is the percentile interval of the resamples: the 51st smallest
//! and the 51st largest of 2000 (2.5% in each tail, the same rank from each
//! end, so that swapping the method and the reference negates the interval
//! exactly). With one draw the first stage always picks it, and the interval
//! is the trials' alone.
//!
//! The resamples come from one stream per sweep point,
//! `crate::world::seed::bootstrap_rng(seed, point)`, started afresh for every
//! method: every method at a point is resampled with the same picks, and the
//! result is the same whatever the thread count.
//!
//! # Limits
//!
//! - The interval is about the population of draws the scenario samples
//!   from, estimated from `J` of them (10 in the shipped setups): with so
//!   few, a percentile interval is approximate and tends to be narrow (the
//!   first stage alone gives variance `(J - 1) / J` of the usual estimate).
//!   The second stage adds the within-draw variance once more (about
//!   `s_w^2 / (J n)`, Davison and Hinkley 1997, section 3.8), which pushes
//!   the other way; neither effect is large at `J = 10`, `n = 100`.
//! - With one draw the interval speaks of that population only.
//! - Each interval is a 95% interval on its own: a table of many intervals
//!   has no multiple-comparison correction, and with no true difference
//!   about one in twenty would exclude 0 by chance.
//! - Different sweep points draw independent populations: a change across
//!   `N` is not paired, only methods at one point are.

use crate::config::method::Method;
use auctioneer::Mechanism;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Bootstrap resamples per interval.
pub const RESAMPLES: usize = 2000;

/// Resamples below the interval's low end, and above its high end: 2.5% of
/// [`RESAMPLES`] in each tail.
const TAIL: usize = RESAMPLES / 40;

/// The reference `scenario run` compares against unless `--against` says
/// otherwise.
pub const DEFAULT_REFERENCE: Method = Method::Auction(Mechanism::RegretIterative);

/// The reference for a scenario's methods when `--against` is not given:
/// [`DEFAULT_REFERENCE`] if listed, otherwise the first method listed (and
/// `false`, so that the caller can say so).
pub fn default_reference(methods: &[Method]) -> (Method, bool) {
    if methods.contains(&DEFAULT_REFERENCE) || methods.is_empty() {
        (DEFAULT_REFERENCE, true)
    } else {
        (methods[0], false)
    }
}

/// One method's paired difference from a reference at one sweep point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairedDifference {
    /// The mean over draws of the draw's mean paired difference.
    pub diff: f64,
    /// The 95% percentile bootstrap interval's ends.
    pub low: f64,
    pub high: f64,
    /// Trials per draw that were paired (the fewest over draws).
    pub trials: u32,
}

/// The paired difference `method - reference` and its bootstrap interval
/// (see the module's documentation). `method[j]` and `reference[j]` are
/// draw `j`'s per-trial rewards, trial `t` at index `t`; `rng` must be the
/// sweep point's fresh [`crate::world::seed::bootstrap_rng`] stream.
///
/// # Panics
///
/// If there are no draws, if the two have different numbers of draws, or if
/// a draw has no trial in common.
pub fn paired_difference(
    method: &[&[f64]],
    reference: &[&[f64]],
    mut rng: ChaCha8Rng,
) -> PairedDifference {
    assert!(!method.is_empty(), "a paired difference needs a draw");
    assert_eq!(method.len(), reference.len(), "draws of the two methods");
    let diffs: Vec<Vec<f64>> = method
        .iter()
        .zip(reference)
        .map(|(a, r)| a.iter().zip(r.iter()).map(|(a, r)| a - r).collect())
        .collect();
    assert!(
        diffs.iter().all(|d| !d.is_empty()),
        "every draw needs a common trial"
    );
    let mean = |values: &[f64]| values.iter().sum::<f64>() / values.len() as f64;
    let draw_means: Vec<f64> = diffs.iter().map(|d| mean(d)).collect();
    let diff = mean(&draw_means);
    let n_draws = diffs.len() as u32;
    let mut stats = Vec::with_capacity(RESAMPLES);
    let mut picked = Vec::with_capacity(diffs.len());
    for _ in 0..RESAMPLES {
        picked.clear();
        for _ in 0..n_draws {
            let d = &diffs[rng.random_range(0..n_draws) as usize];
            let n = d.len() as u32;
            let sum: f64 = (0..n).map(|_| d[rng.random_range(0..n) as usize]).sum();
            picked.push(sum / f64::from(n));
        }
        stats.push(mean(&picked));
    }
    stats.sort_by(f64::total_cmp);
    PairedDifference {
        diff,
        low: stats[TAIL],
        high: stats[RESAMPLES - 1 - TAIL],
        trials: diffs.iter().map(Vec::len).min().unwrap_or(0) as u32,
    }
}

/// Mean and sample standard deviation.
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Point;
    use crate::world::seed::bootstrap_rng;

    const POINT: Point = Point {
        patients: 4,
        resources: 4,
        conditions: 4,
        pathway_length: 4,
    };

    fn rng() -> ChaCha8Rng {
        bootstrap_rng(2013, POINT)
    }

    fn slices(draws: &[Vec<f64>]) -> Vec<&[f64]> {
        draws.iter().map(Vec::as_slice).collect()
    }

    /// Rewards that vary by draw and by trial, all small integers so that
    /// adding a dyadic constant is exact.
    fn rewards(n_draws: usize, n_trials: usize) -> Vec<Vec<f64>> {
        (0..n_draws)
            .map(|d| {
                (0..n_trials)
                    .map(|t| ((d * 7 + t * 3) % 11) as f64 - 5.0)
                    .collect()
            })
            .collect()
    }

    /// Noisy rewards from a seeded stream: a draw effect plus trial noise.
    fn noisy(n_draws: usize, n_trials: usize, seed: u64, shift: f64) -> Vec<Vec<f64>> {
        use rand::SeedableRng;
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        (0..n_draws)
            .map(|_| {
                let effect: f64 = r.random_range(-3.0..3.0);
                (0..n_trials)
                    .map(|_| shift + effect + r.random_range(-1.0..1.0))
                    .collect()
            })
            .collect()
    }

    #[test]
    fn a_constant_difference_gives_a_zero_width_interval_at_it() {
        // (draws, trials, constant)
        let cases: &[(usize, usize, f64)] = &[
            (10, 100, 0.5),
            (10, 100, -2.25),
            (1, 7, 3.0),
            (3, 1, -0.125),
        ];
        for &(n_draws, n_trials, c) in cases {
            let reference = rewards(n_draws, n_trials);
            let method: Vec<Vec<f64>> = reference
                .iter()
                .map(|d| d.iter().map(|r| r + c).collect())
                .collect();
            let p = paired_difference(&slices(&method), &slices(&reference), rng());
            let expected = PairedDifference {
                diff: c,
                low: c,
                high: c,
                trials: n_trials as u32,
            };
            assert_eq!(p, expected, "{n_draws} draws x {n_trials} trials");
        }
    }

    #[test]
    fn identical_methods_differ_by_exactly_zero() {
        let a = noisy(10, 100, 1, 0.0);
        let p = paired_difference(&slices(&a), &slices(&a), rng());
        assert_eq!((p.diff, p.low, p.high), (0.0, 0.0, 0.0));
    }

    #[test]
    fn swapping_the_reference_negates_the_interval() {
        for (n_draws, n_trials) in [(10, 100), (1, 20), (4, 10)] {
            let a = noisy(n_draws, n_trials, 2, 0.3);
            let b = noisy(n_draws, n_trials, 3, 0.0);
            let ab = paired_difference(&slices(&a), &slices(&b), rng());
            let ba = paired_difference(&slices(&b), &slices(&a), rng());
            assert!(ab.low < ab.high, "a noisy difference has a width");
            assert_eq!(ba.diff.to_bits(), (-ab.diff).to_bits());
            assert_eq!(ba.low.to_bits(), (-ab.high).to_bits());
            assert_eq!(ba.high.to_bits(), (-ab.low).to_bits());
        }
    }

    #[test]
    fn only_the_trials_both_ran_are_paired() {
        // UCT runs the first 3 trials of 5: trials 3 and 4 of the reference
        // must not count.
        let reference = vec![vec![1.0, 2.0, 3.0, 100.0, 100.0]; 2];
        let method = vec![vec![2.0, 3.0, 4.0]; 2];
        let p = paired_difference(&slices(&method), &slices(&reference), rng());
        assert_eq!((p.diff, p.low, p.high, p.trials), (1.0, 1.0, 1.0, 3));
        let back = paired_difference(&slices(&reference), &slices(&method), rng());
        assert_eq!((back.diff, back.trials), (-1.0, 3));
    }

    #[test]
    fn one_draw_gets_its_interval_from_the_trials() {
        let a = noisy(1, 100, 4, 0.5);
        let b = noisy(1, 100, 5, 0.0);
        let p = paired_difference(&slices(&a), &slices(&b), rng());
        assert!(p.low < p.diff && p.diff < p.high, "{p:?}");
    }

    /// With one trial per draw the bootstrap is the plain one over draws, so
    /// its interval's half-width is close to 1.96 standard errors.
    #[test]
    fn the_interval_has_the_width_of_the_standard_error() {
        let n_draws = 200;
        let a = noisy(n_draws, 1, 6, 1.0);
        let b = vec![vec![0.0]; n_draws];
        let p = paired_difference(&slices(&a), &slices(&b), rng());
        let values: Vec<f64> = a.iter().map(|d| d[0]).collect();
        let (mean, std) = mean_std(&values);
        assert_eq!(p.diff, mean);
        let half = (p.high - p.low) / 2.0;
        let expected = 1.96 * std / (n_draws as f64).sqrt();
        assert!(
            (half / expected - 1.0).abs() < 0.15,
            "half-width {half}, 1.96 se {expected}"
        );
        assert!(p.low < mean && mean < p.high);
    }

    /// The picks are the point's stream's: the same data give the same
    /// interval, another point's stream another one.
    #[test]
    fn the_interval_is_a_function_of_the_data_and_the_points_stream() {
        let a = noisy(10, 50, 7, 0.2);
        let b = noisy(10, 50, 8, 0.0);
        let once = paired_difference(&slices(&a), &slices(&b), rng());
        let again = paired_difference(&slices(&a), &slices(&b), rng());
        assert_eq!(once, again);
        let other = Point {
            patients: 5,
            ..POINT
        };
        let elsewhere = paired_difference(&slices(&a), &slices(&b), bootstrap_rng(2013, other));
        assert_eq!(once.diff, elsewhere.diff);
        assert_ne!((once.low, once.high), (elsewhere.low, elsewhere.high));
    }

    #[test]
    fn the_default_reference_is_regret_iterative_else_the_first_listed() {
        let ri = DEFAULT_REFERENCE;
        let fcfs = Method::Auction(Mechanism::Fcfs);
        let cases: &[(&[Method], (Method, bool))] = &[
            (&[fcfs, ri], (ri, true)),
            (&[ri], (ri, true)),
            (&[fcfs, Method::Uct], (fcfs, false)),
        ];
        for (methods, expected) in cases {
            assert_eq!(default_reference(methods), *expected, "{methods:?}");
        }
    }
}

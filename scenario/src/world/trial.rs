//! One trial of a scenario, resolved from the command line's sizes and
//! indices and checked against the scenario: what `simulate`, `inspect`,
//! `deploy` and `launch` share. Every error names the flag and the value.

use crate::config::{Scenario, SweepPoint};
use agent::belief::BeliefMode;
use std::path::Path;

/// The size flags, as given: `--patients`, and `--resources` and
/// `--pathway-length` where the scenario sweeps them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sizes {
    pub patients: u32,
    pub resources: Option<u32>,
    pub pathway_length: Option<u32>,
    /// `--beliefs`, needed where the scenario sweeps belief modes.
    pub beliefs: Option<BeliefMode>,
    /// `--rate`, the Poisson arrival rate: needed where the scenario sweeps
    /// `[arrivals] rate`, refused where it has no Poisson arrivals.
    pub rate: Option<f64>,
}

/// A bad flag: `--flag: message`, exit status 2 (the one flag error of
/// every binary).
pub use net::FlagError;

/// The sweep point for `sizes`: a size given on the command line, or the
/// scenario's only value; a swept size must be given. Like `--patients`,
/// `--resources` and `--beliefs`, `--rate` takes any valid value, in the
/// file's list or not (checked as the file's rates are, against
/// `--patients`).
pub fn point(file: &Path, scenario: &Scenario, sizes: Sizes) -> Result<SweepPoint, FlagError> {
    if sizes.patients == 0 {
        return Err(FlagError(
            "--patients: expected at least 1, found 0".to_string(),
        ));
    }
    let m = pick(file, "resources", sizes.resources, &scenario.resources)?;
    let k = pick(
        file,
        "pathway-length",
        sizes.pathway_length,
        &scenario.pathway_length,
    )?;
    if !scenario.ward.conditions.is_empty() {
        // Named conditions fix both sizes (the scenario's only values).
        for (flag, given, fixed) in [
            ("resources", m, scenario.resources[0]),
            ("pathway-length", k, scenario.pathway_length[0]),
        ] {
            if given != fixed {
                return Err(FlagError(format!(
                    "--{flag}: {given}, but {}'s [[ward.condition]] fixes it to {fixed}",
                    file.display()
                )));
            }
        }
    }
    if k > m {
        return Err(FlagError(format!(
            "--pathway-length: {k} is larger than the number of resources {m}"
        )));
    }
    let beliefs = match (sizes.beliefs, scenario.beliefs.as_slice()) {
        (Some(b), _) => b,
        (None, [only]) => *only,
        (None, modes) => {
            let names: Vec<&str> = modes.iter().map(|m| m.name()).collect();
            return Err(FlagError(format!(
                "--beliefs is needed: {} sweeps it over {names:?}",
                file.display()
            )));
        }
    };
    let rate = match (sizes.rate, scenario.ward.rates()) {
        (Some(r), []) => {
            return Err(FlagError(format!(
                "--rate: {r}, but {} has no Poisson arrivals ([arrivals] rate)",
                file.display()
            )))
        }
        (Some(r), _) => {
            crate::config::check_rate(r, sizes.patients)
                .map_err(|m| FlagError(format!("--rate: {m}")))?;
            Some(r)
        }
        (None, []) => None,
        (None, [only]) => Some(*only),
        (None, rates) => {
            return Err(FlagError(format!(
                "--rate is needed: {} sweeps it over {}",
                file.display(),
                show_rates(rates)
            )));
        }
    };
    Ok(scenario
        .point(sizes.patients, m, k)
        .with_beliefs(beliefs)
        .with_rate(rate))
}

/// Rates as a file would write them: `[0.25, 0.8, 2]`.
fn show_rates(rates: &[f64]) -> String {
    let shown: Vec<String> = rates.iter().map(f64::to_string).collect();
    format!("[{}]", shown.join(", "))
}

/// The one size resolver: the flag's value, or the scenario's only one.
fn pick(file: &Path, flag: &str, given: Option<u32>, values: &[u32]) -> Result<u32, FlagError> {
    match (given, values) {
        (Some(0), _) => Err(FlagError(format!("--{flag}: expected at least 1, found 0"))),
        (Some(v), _) => Ok(v),
        (None, [only]) => Ok(*only),
        (None, _) => Err(FlagError(format!(
            "--{flag} is needed: {} sweeps it over {values:?}",
            file.display()
        ))),
    }
}

/// Checks `--draw` against the scenario's `draws`.
pub fn check_draw(file: &Path, scenario: &Scenario, draw: u32) -> Result<(), FlagError> {
    check_index(file, "draw", "draws", draw, scenario.draws)
}

/// Checks `--trial` against the scenario's `trials`.
pub fn check_trial(file: &Path, scenario: &Scenario, trial: u32) -> Result<(), FlagError> {
    check_index(file, "trial", "trials", trial, scenario.trials)
}

fn check_index(file: &Path, flag: &str, field: &str, v: u32, n: u32) -> Result<(), FlagError> {
    if v >= n {
        return Err(FlagError(format!(
            "--{flag}: {v} is out of range: {} has {field} = {n} (0..{n})",
            file.display()
        )));
    }
    Ok(())
}

/// A scenario's trial: its sweep point, draw and trial, checked.
#[derive(Clone, Debug)]
pub struct Trial {
    pub scenario: Scenario,
    pub point: SweepPoint,
    pub draw: u32,
    pub trial: u32,
}

impl Trial {
    /// Resolves and checks the sizes, the draw and the trial.
    pub fn resolve(
        file: &Path,
        scenario: Scenario,
        sizes: Sizes,
        draw: u32,
        trial: u32,
    ) -> Result<Trial, FlagError> {
        let point = point(file, &scenario, sizes)?;
        check_draw(file, &scenario, draw)?;
        check_trial(file, &scenario, trial)?;
        Ok(Trial {
            scenario,
            point,
            draw,
            trial,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_indices_are_checked_against_the_scenario() {
        let text = r#"
            patients = 3
            resources = [2, 4]
            conditions = 2
            pathway_length = 2
            horizon = 6
            draws = 2
            trials = 3
            mechanisms = ["fcfs"]
            seed = 1
        "#;
        let f = Path::new("s.toml");
        let s = Scenario::parse(text, f).expect("valid");
        let sizes = |patients, resources, pathway_length| Sizes {
            patients,
            resources,
            pathway_length,
            beliefs: None,
            rate: None,
        };
        let ok = Trial::resolve(f, s.clone(), sizes(3, Some(4), None), 1, 2).expect("valid");
        assert_eq!(ok.point.point.resources, 4);
        assert_eq!(ok.point.point.pathway_length, 2);
        let cases: &[(Sizes, u32, u32, &str)] = &[
            (
                sizes(3, None, None),
                0,
                0,
                "--resources is needed: s.toml sweeps it over [2, 4]",
            ),
            (
                sizes(0, Some(2), None),
                0,
                0,
                "--patients: expected at least 1",
            ),
            (
                sizes(3, Some(0), None),
                0,
                0,
                "--resources: expected at least 1",
            ),
            (
                sizes(3, Some(2), Some(3)),
                0,
                0,
                "--pathway-length: 3 is larger",
            ),
            (
                sizes(3, Some(2), None),
                2,
                0,
                "--draw: 2 is out of range: s.toml has draws = 2",
            ),
            (sizes(3, Some(2), None), 0, 3, "--trial: 3 is out of range"),
        ];
        let swept = Scenario::parse(&format!("beliefs = [\"paper\", \"learned\"]\n{text}"), f)
            .expect("valid");
        let e = Trial::resolve(f, swept.clone(), sizes(3, Some(2), None), 0, 0)
            .expect_err("--beliefs needed");
        assert!(
            e.0.contains("--beliefs is needed: s.toml sweeps it over [\"paper\", \"learned\"]"),
            "{e}"
        );
        let picked = Sizes {
            beliefs: Some(BeliefMode::Learned),
            ..sizes(3, Some(2), None)
        };
        let ok = Trial::resolve(f, swept, picked, 0, 0).expect("valid");
        assert_eq!(ok.point.beliefs, BeliefMode::Learned);
        for (sz, draw, trial, word) in cases {
            let e = Trial::resolve(f, s.clone(), *sz, *draw, *trial).expect_err(word);
            assert!(e.0.contains(word), "{e}");
        }
    }

    /// `--rate` as the size flags: needed where the file sweeps it, any
    /// valid rate taken, refused without Poisson arrivals.
    #[test]
    fn the_rate_flag_picks_a_rate_like_the_size_flags() {
        let text = r#"
            patients = [3, 5]
            resources = 2
            conditions = 2
            pathway_length = 2
            horizon = 6
            draws = 2
            trials = 3
            mechanisms = ["fcfs"]
            seed = 1
        "#;
        let f = Path::new("s.toml");
        let at = |rates: &str| {
            Scenario::parse(&format!("{text}\n[arrivals]\nrate = {rates}\n"), f).expect("valid")
        };
        let sizes = |rate| Sizes {
            patients: 3,
            resources: None,
            pathway_length: None,
            beliefs: None,
            rate,
        };
        let swept = at("[0.25, 0.8, 2]");
        let e = point(f, &swept, sizes(None)).expect_err("--rate needed");
        assert_eq!(
            e.0,
            "--rate is needed: s.toml sweeps it over [0.25, 0.8, 2]"
        );
        let picked = point(f, &swept, sizes(Some(0.8))).expect("in the list");
        assert_eq!(picked.rate, Some(0.8));
        // The point of a rate is the sweep's own point at that rate.
        assert_eq!(
            Some(&picked),
            swept
                .points()
                .iter()
                .find(|p| p.rate == Some(0.8) && p.point.patients == 3)
        );
        // Like --patients, a rate outside the list is taken.
        assert_eq!(
            point(f, &swept, sizes(Some(3.5))).expect("valid").rate,
            Some(3.5)
        );
        // One rate: the file's, or the flag's.
        let one = at("0.8");
        assert_eq!(point(f, &one, sizes(None)).expect("valid").rate, Some(0.8));
        assert_eq!(
            point(f, &one, sizes(Some(2.0))).expect("valid").rate,
            Some(2.0)
        );
        let plain = Scenario::parse(text, f).expect("valid");
        assert_eq!(point(f, &plain, sizes(None)).expect("valid").rate, None);
        for (scenario, rate, words) in [
            (&swept, 0.0, "--rate: expected a positive number of patients per step, found 0"),
            (&swept, -1.0, "--rate: expected a positive number of patients per step, found -1"),
            (&swept, f64::NAN, "--rate: expected a positive number of patients per step, found NaN"),
            (&swept, f64::INFINITY, "--rate: expected a positive number of patients per step, found inf"),
            (&swept, 1e-7, "--rate: 0.0000001 patients per step: 3 patients would arrive over about 20000000 steps, more than 5000000"),
            (&plain, 0.8, "--rate: 0.8, but s.toml has no Poisson arrivals ([arrivals] rate)"),
        ] {
            let e = point(f, scenario, sizes(Some(rate))).expect_err(words);
            assert!(e.0.starts_with(words), "{e}");
            assert!(!e.0.contains('\n'), "{e}");
        }
    }

    #[test]
    fn named_conditions_fix_the_size_flags() {
        let s = crate::world::population::tests::named();
        let f = Path::new("ed.toml");
        let sizes = |resources, pathway_length| Sizes {
            patients: 4,
            resources,
            pathway_length,
            beliefs: None,
            rate: None,
        };
        let ok = point(f, &s, sizes(None, None)).expect("the scenario's sizes");
        assert_eq!((ok.point.resources, ok.point.pathway_length), (4, 4));
        point(f, &s, sizes(Some(4), Some(4))).expect("the same, given");
        for (given, words) in [
            (
                sizes(Some(3), None),
                "--resources: 3, but ed.toml's [[ward.condition]] fixes it to 4",
            ),
            (
                sizes(None, Some(2)),
                "--pathway-length: 2, but ed.toml's [[ward.condition]] fixes it to 4",
            ),
        ] {
            let e = point(f, &s, given).expect_err(words);
            assert_eq!(e.0, words);
        }
    }
}

//! Population draws: the condition profiles and every patient's private
//! model for one draw of one sweep point, each from its own seeded stream
//! (see `scenario::world::seed`), and their solved MDPs.

use crate::config::{Arrivals, SweepPoint, Ward};
use crate::world::prior::{
    draw_conditions, draw_criticality, draw_patient, draw_precedence, ConditionProfile, PriorError,
};
use crate::world::seed::{arrivals_rng, conditions_rng, patient_rng, precedence_rng};
use agent::{PatientModel, Policy};
use rand::Rng;

/// How a calibration of the beliefs ended (`calibrate`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibration {
    pub iterations: u32,
    /// The largest move of a belief in the last iteration.
    pub last_move: f64,
    pub converged: bool,
}

/// One draw of one sweep point: what the simulator needs to run trials.
#[derive(Clone, Debug)]
pub struct Population {
    pub point: SweepPoint,
    pub seed: u64,
    pub draw: u32,
    pub conditions: Vec<ConditionProfile>,
    pub patients: Vec<PatientModel>,
    /// `policies[i]` is patient `i`'s solved MDP.
    pub policies: Vec<Policy>,
    /// `beliefs = "calibrated"`: how the calibration ended, and each
    /// patient's calibrated belief table (empty otherwise), which its
    /// policy is solved with.
    pub calibration: Option<Calibration>,
    pub tables: Vec<agent::belief::ObtentionTable>,
    /// The ward beyond the paper's (docs/model.md §10, "Wards beyond the
    /// paper").
    pub ward: Ward,
    /// Per resource, its copies and the steps a use takes.
    pub copies: Vec<u32>,
    pub durations: Vec<u32>,
    /// `arrivals[i]`: the step patient `i` arrives at (all 0 in the
    /// paper's model, docs/model.md §10.6).
    pub arrivals: Vec<u32>,
}

/// The condition profiles of a draw on the paper's ward (docs/model.md
/// §3.1).
pub fn conditions(
    seed: u64,
    point: SweepPoint,
    draw: u32,
) -> Result<Vec<ConditionProfile>, PriorError> {
    conditions_in(seed, point, &Ward::default(), draw)
}

/// The condition profiles of a draw in `ward`: docs/model.md §3.1's, with
/// `precedence < 1` each pathway's partial order from its own stream, and
/// with named conditions the file's (docs/model.md "Named conditions").
pub fn conditions_in(
    seed: u64,
    point: SweepPoint,
    ward: &Ward,
    draw: u32,
) -> Result<Vec<ConditionProfile>, PriorError> {
    let p = point.point;
    if !ward.conditions.is_empty() {
        return named_conditions(seed, point, ward, draw);
    }
    let mut conditions = draw_conditions(
        &mut conditions_rng(seed, p, draw),
        p.conditions,
        p.resources,
        p.pathway_length,
    )?;
    if ward.precedence < 1.0 {
        for (d, c) in conditions.iter_mut().enumerate() {
            c.after = draw_precedence(
                &mut precedence_rng(seed, p, draw, d as u32),
                p.pathway_length,
                ward.precedence,
            );
        }
    }
    Ok(conditions)
}

/// The file's conditions: one criticality drawn per condition from the
/// draw's condition stream, in file order, whether or not the file gives
/// it (its value, when given, replaces the draw); the pathways, orders and
/// shares are the file's.
fn named_conditions(
    seed: u64,
    point: SweepPoint,
    ward: &Ward,
    draw: u32,
) -> Result<Vec<ConditionProfile>, PriorError> {
    let p = point.point;
    let names = ward.conditions.len() as u32;
    if p.resources as usize != ward.names.len() || p.conditions != names {
        return Err(PriorError::NamedSizes {
            resources: p.resources,
            conditions: p.conditions,
            names: ward.names.len() as u32,
            named: names,
        });
    }
    let mut rng = conditions_rng(seed, p, draw);
    Ok(ward
        .conditions
        .iter()
        .map(|c| {
            let drawn = draw_criticality(&mut rng);
            ConditionProfile {
                criticality: c.criticality.unwrap_or(drawn),
                pathway: c.pathway.clone(),
                after: c.after.clone(),
                share: c.share,
            }
        })
        .collect())
}

/// The arrival steps of a draw's `n` patients (docs/model.md "Arrivals over
/// time"): all 0, the fixed list, or the first `n` arrivals of a Poisson
/// process of the point's rate ([`Ward::rate_of`]) from the draw's arrival
/// stream. The stream's key has no rate: at every rate the same uniforms,
/// each gap `-ln(u) / rate`.
pub fn arrivals(seed: u64, point: SweepPoint, ward: &Ward, draw: u32) -> Vec<u32> {
    let n = point.point.patients as usize;
    match (&ward.arrivals, ward.rate_of(&point)) {
        (Arrivals::Together, _) | (Arrivals::Poisson(_), None) => vec![0; n],
        (Arrivals::Fixed(steps), _) => steps[..n.min(steps.len())].to_vec(),
        (Arrivals::Poisson(_), Some(rate)) => {
            let mut rng = arrivals_rng(seed, point.point, draw);
            let mut at = 0.0f64;
            (0..n)
                .map(|i| {
                    if i > 0 {
                        // Exp(rate) by inversion of a uniform in (0, 1].
                        let u: f64 = 1.0 - rng.random::<f64>();
                        at += -u.ln() / rate;
                    }
                    at.floor().min(f64::from(u32::MAX / 2)) as u32
                })
                .collect()
        }
    }
}

/// Patient `index`'s private model in a draw. Needs only the draw's
/// condition profiles, so a patient's own process can rebuild it alone.
pub fn patient(
    seed: u64,
    point: SweepPoint,
    draw: u32,
    conditions: &[ConditionProfile],
    index: u32,
) -> Result<PatientModel, PriorError> {
    draw_patient(
        &mut patient_rng(seed, point.point, draw, index),
        conditions,
        point.point.patients,
    )
}

/// Gives `model` its pathway's copies and durations by position, from the
/// ward's per resource (none when every resource has the paper's one,
/// docs/model.md §10.1).
pub fn fit_to_ward(model: &mut PatientModel, copies: &[u32], durations: &[u32]) {
    let by_position = |values: &[u32]| -> Vec<u32> {
        if values.iter().all(|&v| v == 1) {
            Vec::new()
        } else {
            model.pathway.iter().map(|&r| values[r as usize]).collect()
        }
    };
    model.copies = by_position(copies);
    model.durations = by_position(durations);
}

impl Population {
    /// Draws the population and solves every patient's MDP with the
    /// beliefs its models give. Drawing never runs a simulation: with
    /// `beliefs = "calibrated"` the calibration is a step of its own
    /// (`calibrate::draw` draws and calibrates, as every run does), and
    /// until it is made `calibration` is `None`.
    pub fn draw(seed: u64, point: SweepPoint, draw: u32) -> Result<Population, PriorError> {
        Population::draw_in(seed, point, &Ward::default(), draw)
    }

    /// [`Population::draw`] in `ward`: its pathways' partial orders, every
    /// model's copies and durations by position, and the arrivals.
    pub fn draw_in(
        seed: u64,
        point: SweepPoint,
        ward: &Ward,
        draw: u32,
    ) -> Result<Population, PriorError> {
        let conditions = conditions_in(seed, point, ward, draw)?;
        let m = point.point.resources;
        let copies = ward.copies.of(m);
        let durations = ward.durations.of(m);
        let mut patients = (0..point.point.patients)
            .map(|i| patient(seed, point, draw, &conditions, i))
            .collect::<Result<Vec<_>, _>>()?;
        for model in &mut patients {
            fit_to_ward(model, &copies, &durations);
        }
        let policies = patients
            .iter()
            .map(|m| Policy::solve(m, point.horizon))
            .collect();
        Ok(Population {
            point,
            seed,
            draw,
            conditions,
            patients,
            policies,
            calibration: None,
            tables: Vec::new(),
            ward: ward.clone(),
            copies,
            durations,
            arrivals: arrivals(seed, point, ward, draw),
        })
    }

    pub fn n_patients(&self) -> usize {
        self.patients.len()
    }

    pub fn n_resources(&self) -> usize {
        self.point.point.resources as usize
    }

    /// Each patient's own horizon `tau`, counted from its arrival.
    pub fn horizon(&self) -> u32 {
        self.point.horizon
    }

    /// The steps of the run: the last arrival plus `tau` (`tau` in the
    /// paper's model, docs/model.md §10.6).
    pub fn run_steps(&self) -> u32 {
        self.arrivals
            .iter()
            .copied()
            .max()
            .unwrap_or(0)
            .saturating_add(self.horizon())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::config::Scenario;
    use std::path::Path;

    /// An emergency department of four resources and three named conditions
    /// of lengths 1, 2 and 4, one a partial order, one with a fixed
    /// criticality.
    pub(crate) const NAMED: &str = r#"
name = "ed"
patients = [4]
horizon = 10
draws = 2
trials = 3
mechanisms = ["regret-iterative", "regret-single", "value-iterative", "fcfs", "sickest-first", "regret-matching"]
seed = 11

[ward]
names = ["triage", "bloods", "x-ray", "ct"]
copies = [2, 1, 1, 1]
durations = [1, 2, 1, 1]

[[ward.condition]]
name = "minor"
pathway = ["triage"]
share = 2

[[ward.condition]]
name = "injury"
pathway = ["triage", "x-ray"]
share = 1

[[ward.condition]]
name = "chest pain"
pathway = ["triage", "bloods", "x-ray", "ct"]
after = { bloods = ["triage"], x-ray = ["triage"], ct = ["bloods", "x-ray"] }
criticality = 2
share = 1

[arrivals]
rate = 1
"#;

    pub(crate) fn named() -> Scenario {
        Scenario::parse(NAMED, Path::new("ed.toml")).expect("valid")
    }

    #[test]
    fn named_conditions_are_the_files_with_drawn_criticalities() {
        let s = named();
        let point = s.points()[0];
        for draw in 0..3 {
            let conditions = conditions_in(s.seed, point, &s.ward, draw).expect("valid");
            // One criticality per condition from the condition stream, in
            // file order, drawn whether or not the file gives it.
            let mut rng = conditions_rng(s.seed, point.point, draw);
            let drawn: Vec<f64> = (0..3).map(|_| draw_criticality(&mut rng)).collect();
            assert_eq!(conditions[0].criticality.to_bits(), drawn[0].to_bits());
            assert_eq!(conditions[1].criticality.to_bits(), drawn[1].to_bits());
            assert_eq!(conditions[2].criticality, 2.0, "the file's");
            for (c, named) in conditions.iter().zip(&s.ward.conditions) {
                assert_eq!(c.pathway, named.pathway);
                assert_eq!(c.after, named.after);
                assert_eq!(c.share, named.share);
            }
            let population = Population::draw_in(s.seed, point, &s.ward, draw).expect("valid");
            for model in &population.patients {
                assert_eq!(model.pathway, conditions[model.condition].pathway);
                assert_eq!(model.after, conditions[model.condition].after);
                let durations: Vec<u32> = model
                    .pathway
                    .iter()
                    .map(|&r| population.durations[r as usize])
                    .collect();
                assert_eq!(model.durations, durations);
            }
        }
        // A point whose sizes are not the named conditions' is refused.
        let mut wrong = point;
        wrong.point.resources = 3;
        assert!(matches!(
            conditions_in(s.seed, wrong, &s.ward, 0),
            Err(PriorError::NamedSizes { resources: 3, .. })
        ));
    }

    #[test]
    fn shares_weigh_each_patients_condition() {
        // Shares 2 : 1 : 1 over 40 patients x 100 draws.
        let s = Scenario::parse(
            &NAMED.replace("patients = [4]", "patients = [40]"),
            Path::new("ed.toml"),
        )
        .expect("valid");
        let point = s.points()[0];
        let mut counts = [0u32; 3];
        for draw in 0..100 {
            let conditions = conditions_in(s.seed, point, &s.ward, draw).expect("valid");
            for i in 0..40 {
                counts[patient(s.seed, point, draw, &conditions, i)
                    .expect("valid")
                    .condition] += 1;
            }
        }
        let total = f64::from(counts.iter().sum::<u32>());
        for (d, expected) in [(0, 0.5), (1, 0.25), (2, 0.25)] {
            let share = f64::from(counts[d]) / total;
            assert!(
                (share - expected).abs() < 0.03,
                "condition {d}: {share} ({counts:?})"
            );
        }
        // Without shares, docs/model.md §3.2's uniform draw: the same
        // condition as
        // `Uniform{0..D}` from the patient stream, patient by patient.
        let mut uniform = s.ward.clone();
        for c in &mut uniform.conditions {
            c.share = None;
        }
        let conditions = conditions_in(s.seed, point, &uniform, 0).expect("valid");
        for i in 0..40 {
            let mut rng = patient_rng(s.seed, point.point, 0, i);
            let expected = rng.random_range(0..3usize);
            let model = patient(s.seed, point, 0, &conditions, i).expect("valid");
            assert_eq!(model.condition, expected);
        }
    }
}

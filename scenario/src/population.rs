//! Population draws: the condition profiles and every patient's private
//! model for one draw of one sweep point, each from its own seeded stream
//! (see `agent::seed`), and their solved MDPs.

use crate::calibrate::{calibrate, Calibration};
use crate::config::SweepPoint;
use agent::belief::BeliefMode;
use agent::prior::{draw_conditions, draw_patient, ConditionProfile, PriorError};
use agent::seed::{conditions_rng, patient_rng};
use agent::{PatientModel, Policy};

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
}

/// The condition profiles of a draw.
pub fn conditions(
    seed: u64,
    point: SweepPoint,
    draw: u32,
) -> Result<Vec<ConditionProfile>, PriorError> {
    let p = point.point;
    draw_conditions(
        &mut conditions_rng(seed, p, draw),
        p.conditions,
        p.resources,
        p.pathway_length,
    )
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

impl Population {
    /// Draws the population and solves every patient's MDP; with
    /// `beliefs = "calibrated"`, calibrates the beliefs first
    /// (`scenario::calibrate`).
    pub fn draw(seed: u64, point: SweepPoint, draw: u32) -> Result<Population, PriorError> {
        let conditions = conditions(seed, point, draw)?;
        let patients = (0..point.point.patients)
            .map(|i| patient(seed, point, draw, &conditions, i))
            .collect::<Result<Vec<_>, _>>()?;
        let policies = patients
            .iter()
            .map(|m| Policy::solve(m, point.horizon))
            .collect();
        let mut population = Population {
            point,
            seed,
            draw,
            conditions,
            patients,
            policies,
            calibration: None,
            tables: Vec::new(),
        };
        if point.beliefs == BeliefMode::Calibrated {
            let c =
                calibrate(&mut population).map_err(|e| PriorError::Calibration(e.to_string()))?;
            population.calibration = Some(c);
        }
        Ok(population)
    }

    pub fn n_patients(&self) -> usize {
        self.patients.len()
    }

    pub fn n_resources(&self) -> usize {
        self.point.point.resources as usize
    }

    pub fn horizon(&self) -> u32 {
        self.point.horizon
    }
}

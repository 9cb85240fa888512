//! The patient card: the one file a patient's process is started from.
//!
//! It holds what this patient alone knows, and the public facts of the ward
//! it joins:
//!
//! - `ward`: a copy of the run's ward (`protocol::ward`: run id, sizes,
//!   horizon, mechanism, digest), which the agent registers with;
//! - `patient`: its index in the run;
//! - `model`: its private model (pathway, criticality, health model,
//!   obtention beliefs), exactly as the simulator draws it;
//! - `rewards`: the reward table `Phi` it plans with, which must be the
//!   paper's (docs/model.md §2.5; this build implements no other);
//! - `health_uniforms`: one uniform in `[0, 1)` per step of the horizon, the
//!   numbers the simulator's health stream gives this patient in this trial;
//! - `beliefs`: how the patient forms its obtention belief
//!   (`agent::belief`: `paper` when absent; with `calibrated`, the card's
//!   `calibrated` table, one belief per step, health level and resource
//!   state, is what it plans with; with `learned`, the agent learns from
//!   the public market statistics during the run).
//!
//! There is no seed in a card, and nothing that depends on another patient:
//! the uniforms are the stream's outputs, not the stream's seed (a stream
//! seed from `seed::derive` together with the public coordinates would give
//! the scenario seed back). Two deployments that differ only in another
//! patient's model give this patient the same card, byte for byte.
//!
//! Parsing is pure (text in, validated [`PatientCard`] out); the process
//! reads the file. Every error names the file, the field and the value.

use crate::belief::{BeliefMode, ObtentionTable};
use crate::model::ResourceState;
use crate::model::{PatientModel, REWARD};
use crate::solver::Policy;
use protocol::input::{from_json, InputError};
use protocol::ward::{Ward, WardFile};
use protocol::PatientId;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The `format` field of a patient card.
pub const CARD_FORMAT: &str = "aucmdp-patient-card";
/// The card's format version.
pub const CARD_VERSION: u32 = 2;

/// A validated patient card.
#[derive(Clone, Debug, PartialEq)]
pub struct PatientCard {
    pub ward: Ward,
    pub patient: PatientId,
    pub model: PatientModel,
    /// `health_uniforms[t]` is step `t`'s health uniform; one per step of
    /// the ward's horizon.
    pub health_uniforms: Vec<f64>,
    /// How the patient forms its obtention belief.
    pub beliefs: BeliefMode,
    /// `beliefs = "calibrated"`: `calibrated[t][s][h]`, the belief at step
    /// `t`, resource state `s` (index order) and health `h`; empty
    /// otherwise.
    pub calibrated: Vec<Vec<[f64; 3]>>,
}

/// The card as it is written, before validation.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CardFile {
    format: String,
    version: u32,
    ward: WardFile,
    patient: PatientId,
    model: PatientModel,
    rewards: [[f64; 3]; 3],
    health_uniforms: Vec<f64>,
    /// Absent (and not written) for the paper's beliefs, so that a card of
    /// the paper's model reads as before.
    #[serde(default, skip_serializing_if = "is_paper")]
    beliefs: BeliefMode,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    calibrated: Vec<Vec<[f64; 3]>>,
}

fn is_paper(b: &BeliefMode) -> bool {
    *b == BeliefMode::Paper
}

impl PatientCard {
    /// A card from its parts, validated as a loaded one is (`file` names it
    /// in errors).
    pub fn new(
        ward: Ward,
        patient: PatientId,
        model: PatientModel,
        health_uniforms: Vec<f64>,
        file: &Path,
    ) -> Result<PatientCard, InputError> {
        let card = PatientCard {
            ward,
            patient,
            model,
            health_uniforms,
            beliefs: BeliefMode::Paper,
            calibrated: Vec::new(),
        };
        card.validate(file)?;
        Ok(card)
    }

    /// The same card with another belief mode (and, for `calibrated`, its
    /// table), validated as a loaded one is.
    pub fn with_beliefs(
        self,
        beliefs: BeliefMode,
        calibrated: Vec<Vec<[f64; 3]>>,
        file: &Path,
    ) -> Result<PatientCard, InputError> {
        let card = PatientCard {
            beliefs,
            calibrated,
            ..self
        };
        card.validate(file)?;
        Ok(card)
    }

    /// The patient's MDP, solved with the belief it plans with at the start
    /// of the run: the model's own, or the calibrated table.
    pub fn solve(&self) -> Policy {
        let horizon = self.ward.horizon;
        if self.calibrated.is_empty() {
            return Policy::solve(&self.model, horizon);
        }
        let mut table = ObtentionTable::of_model(&self.model);
        table.by_step = self.calibrated.clone();
        Policy::solve_with(&self.model, horizon, &table)
    }

    /// Pretty JSON, with a final newline. Every number is written so that
    /// it reads back to the same bits.
    pub fn to_json(&self) -> String {
        let file = CardFile {
            format: CARD_FORMAT.to_string(),
            version: CARD_VERSION,
            ward: self.ward.to_file(),
            patient: self.patient,
            model: self.model.clone(),
            rewards: REWARD,
            health_uniforms: self.health_uniforms.clone(),
            beliefs: self.beliefs,
            calibrated: self.calibrated.clone(),
        };
        let mut s = serde_json::to_string_pretty(&file).unwrap_or_default();
        s.push('\n');
        s
    }

    /// Parses and validates card text; `file` names it in errors.
    pub fn parse(text: &str, file: &Path) -> Result<PatientCard, InputError> {
        let raw: CardFile = from_json(text, file)?;
        if raw.format != CARD_FORMAT {
            return Err(InputError::field(
                file,
                "format",
                format!("\"{}\", expected \"{CARD_FORMAT}\"", raw.format),
            ));
        }
        if raw.version != CARD_VERSION {
            return Err(InputError::field(
                file,
                "version",
                format!(
                    "{}, but this build reads version {CARD_VERSION}",
                    raw.version
                ),
            ));
        }
        if raw.rewards != REWARD {
            return Err(InputError::field(
                file,
                "rewards",
                format!(
                    "{:?} is not the paper's reward table {REWARD:?}, the only one this build plans with",
                    raw.rewards
                ),
            ));
        }
        let ward = Ward::from_file(raw.ward, file).map_err(|e| e.under("ward"))?;
        PatientCard::new(ward, raw.patient, raw.model, raw.health_uniforms, file)?.with_beliefs(
            raw.beliefs,
            raw.calibrated,
            file,
        )
    }

    fn validate(&self, file: &Path) -> Result<(), InputError> {
        let n = self.ward.patients;
        if self.patient >= n {
            return Err(InputError::field(
                file,
                "patient",
                format!(
                    "{} is out of range: the ward has {n} patients (0..{n})",
                    self.patient
                ),
            ));
        }
        check_model(&self.model, self.ward.resources, self.ward.pathway_length)
            .and_then(|()| check_ward_fit(&self.model, &self.ward))
            .map_err(|(field, message)| InputError::field(file, field, message).under("model"))?;
        if !self.model.is_spec() && !self.calibrated.is_empty() {
            return Err(InputError::field(
                file,
                "calibrated",
                "a calibrated table on a pathway beyond the paper's (a partial order or uses of several steps): calibration covers the paper's chain only".to_string(),
            ));
        }
        let horizon = self.ward.horizon as usize;
        if self.health_uniforms.len() != horizon {
            return Err(InputError::field(
                file,
                "health_uniforms",
                format!(
                    "{} values, but the ward's horizon is {horizon} steps (one each)",
                    self.health_uniforms.len()
                ),
            ));
        }
        let states = ResourceState::count(self.model.k());
        match (self.beliefs, self.calibrated.is_empty()) {
            (BeliefMode::Calibrated, true) => {
                return Err(InputError::field(
                    file,
                    "calibrated",
                    "missing: a card with beliefs = \"calibrated\" carries its table".to_string(),
                ))
            }
            (BeliefMode::Paper | BeliefMode::Learned | BeliefMode::Priced, false) => {
                return Err(InputError::field(
                    file,
                    "calibrated",
                    format!(
                        "a table on a card with beliefs = \"{}\": only \"calibrated\" reads one",
                        self.beliefs
                    ),
                ))
            }
            _ => {}
        }
        if !self.calibrated.is_empty() && self.calibrated.len() != horizon {
            return Err(InputError::field(
                file,
                "calibrated",
                format!(
                    "{} steps, but the ward's horizon is {horizon} steps",
                    self.calibrated.len()
                ),
            ));
        }
        for (t, row) in self.calibrated.iter().enumerate() {
            if row.len() != states {
                return Err(InputError::field(
                    file,
                    format!("calibrated[{t}]"),
                    format!(
                        "{} resource states, but a pathway of {} has {states}",
                        row.len(),
                        self.model.k()
                    ),
                ));
            }
            for (s, p) in row.iter().enumerate() {
                if let Some(h) = p.iter().position(|x| !(0.0..=1.0).contains(x)) {
                    return Err(InputError::field(
                        file,
                        format!("calibrated[{t}][{s}][{h}]"),
                        format!("{} is not a probability", p[h]),
                    ));
                }
            }
        }
        if let Some((t, u)) = self
            .health_uniforms
            .iter()
            .enumerate()
            .find(|(_, u)| !(0.0..1.0).contains(*u))
        {
            return Err(InputError::field(
                file,
                format!("health_uniforms[{t}]"),
                format!("{u} is not in [0, 1)"),
            ));
        }
        Ok(())
    }
}

/// The most resource states a card's pathway may have (its bound,
/// `agent::model::Space::bound`): the limit `scenario` refuses a scenario
/// over, so that a card it deploys always loads and a forged one cannot
/// make the agent enumerate without bound.
pub const MAX_CARD_STATES: u128 = 4_000_000;

/// Checks the model's ward facts against the ward: its precedence (a bit
/// set of earlier positions per position, or empty for the paper's chain,
/// docs/model.md §10.2), and per position its resource's duration and
/// copies, exactly as the ward has them (empty when the ward has the
/// paper's one and one, docs/model.md §10.1).
pub fn check_ward_fit(model: &PatientModel, ward: &Ward) -> Result<(), (String, String)> {
    let err = |field: &str, message: String| Err((field.to_string(), message));
    let k = model.pathway.len();
    if !model.after.is_empty() {
        if model.after.len() != k {
            return err(
                "after",
                format!(
                    "{} bit sets, but the pathway has {k} positions (one each)",
                    model.after.len()
                ),
            );
        }
        if k > 64 {
            return err(
                "after",
                format!("a partial order over {k} positions, more than 64"),
            );
        }
        if let Some((j, mask)) = model
            .after
            .iter()
            .enumerate()
            .find(|(j, &mask)| mask >> j != 0)
        {
            return err(
                &format!("after[{j}]"),
                format!(
                    "{mask:#b} names position {} or later: a position may follow only earlier ones",
                    63 - (mask >> j).leading_zeros() as usize + j
                ),
            );
        }
    }
    for (field, values, of) in [
        ("durations", &model.durations, &ward.durations),
        ("copies", &model.copies, &ward.copies),
    ] {
        let expected: Vec<u32> = if of.is_empty() {
            Vec::new()
        } else {
            model.pathway.iter().map(|&r| of[r as usize]).collect()
        };
        if *values != expected {
            return err(
                field,
                format!("{values:?}, but the ward gives the pathway's resources {expected:?}"),
            );
        }
    }
    if !model.is_spec() {
        let longest = model.durations.iter().copied().max().unwrap_or(1);
        let bound = crate::model::Space::bound(k as u32, longest, false);
        if bound > MAX_CARD_STATES {
            return err(
                "pathway",
                format!(
                    "{k} positions with a partial order or uses of several steps give up to {bound} resource states, more than the most, {MAX_CARD_STATES}"
                ),
            );
        }
    }
    Ok(())
}

/// Checks a model against a run of `m` resources and pathways of length
/// `k`: a pathway of `k` distinct known resources, a finite criticality,
/// probability vectors and probabilities. The error is `(field, message)`,
/// the field relative to the model.
pub fn check_model(model: &PatientModel, m: u32, k: u32) -> Result<(), (String, String)> {
    let err = |field: &str, message: String| Err((field.to_string(), message));
    // Named conditions give pathways of different lengths: the ward's
    // pathway length is the longest.
    if model.pathway.is_empty() || model.pathway.len() > k as usize {
        return err(
            "pathway",
            format!(
                "{} resources, but the run's pathway length is {k} (a pathway has 1 to {k})",
                model.pathway.len()
            ),
        );
    }
    if let Some((i, r)) = model.pathway.iter().enumerate().find(|(_, &r)| r >= m) {
        return err(
            &format!("pathway[{i}]"),
            format!("resource {r}, but the run has {m} resources (0..{m})"),
        );
    }
    let mut sorted = model.pathway.clone();
    sorted.sort_unstable();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return err(
            "pathway",
            format!("resource {} is listed twice in {:?}", w[0], model.pathway),
        );
    }
    if !model.criticality.is_finite() || model.criticality < 0.0 {
        return err(
            "criticality",
            format!("{} is not a finite non-negative number", model.criticality),
        );
    }
    for (c, row) in model.health.weights.iter().enumerate() {
        let sum: f64 = row.iter().sum();
        if row.iter().any(|w| !(0.0..=1.0).contains(w)) || (sum - 1.0).abs() > 1e-9 {
            return err(
                &format!("health.weights[{c}]"),
                format!("{row:?} is not a probability vector"),
            );
        }
    }
    for (h, row) in model.obtention.p.iter().enumerate() {
        if let Some(p) = row.iter().find(|p| !(0.0..=1.0).contains(*p)) {
            return err(
                &format!("obtention.p[{h}]"),
                format!("{p} in {row:?} is not a probability"),
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{HealthModel, ObtentionModel};
    use protocol::keys::RunId;

    fn card() -> PatientCard {
        let ward = Ward::new(RunId::new("r").expect("run"), 3, 4, 2, 4, "fcfs").expect("ward");
        let model = PatientModel {
            condition: 1,
            criticality: 1.5,
            pathway: vec![2, 0],
            health: HealthModel {
                weights: [
                    [0.1, 0.2, 0.7],
                    [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
                    [0.5, 0.25, 0.25],
                    [0.0, 0.0, 1.0],
                ],
            },
            obtention: ObtentionModel {
                p: [[0.1, 0.9], [0.5, 0.123_456_789_012_345_67], [1.0, 0.0]],
            },
            after: Vec::new(),
            durations: Vec::new(),
            copies: Vec::new(),
        };
        // Values whose shortest decimal form needs all 17 digits.
        let uniforms = vec![0.1 + 0.2, 1.0 - f64::EPSILON, 0.0, 0.123_456_789_012_345_67];
        PatientCard::new(ward, 1, model, uniforms, Path::new("c.json")).expect("valid")
    }

    /// A card on a ward beyond the paper's carries its pathway's order,
    /// durations and copies as the ward has them, reads back bit for bit,
    /// and is refused, naming the field, when they do not fit.
    #[test]
    fn a_card_beyond_the_papers_ward_fits_its_ward() {
        let c = card();
        let ward = c
            .ward
            .clone()
            .with_ward(vec![1, 1, 3, 1], vec![2, 1, 1, 1], vec![0, 0, 4])
            .expect("ward");
        let mut model = c.model.clone();
        model.after = vec![0, 0];
        model.durations = vec![1, 2];
        model.copies = vec![3, 1];
        let f = Path::new("c.json");
        let fit = PatientCard::new(ward.clone(), 1, model.clone(), c.health_uniforms.clone(), f)
            .expect("fits");
        assert_eq!(PatientCard::parse(&fit.to_json(), f), Ok(fit.clone()));
        type Change = fn(&mut PatientModel);
        let cases: [(Change, &str); 6] = [
            (|m| m.durations = vec![1, 3], "field `model.durations`: [1, 3], but the ward gives the pathway's resources [1, 2]"),
            (|m| m.durations = vec![], "field `model.durations`: [], but the ward"),
            (|m| m.copies = vec![1, 1], "field `model.copies`: [1, 1], but the ward gives the pathway's resources [3, 1]"),
            (|m| m.after = vec![0], "field `model.after`: 1 bit sets, but the pathway has 2 positions"),
            (|m| m.after = vec![0, 2], "field `model.after[1]`: 0b10 names position 1 or later"),
            (|m| m.after = vec![1, 0], "field `model.after[0]`: 0b1 names position 0 or later"),
        ];
        for (change, word) in cases {
            let mut bad = model.clone();
            change(&mut bad);
            let err = PatientCard::new(ward.clone(), 1, bad, c.health_uniforms.clone(), f)
                .expect_err(word)
                .to_string();
            assert!(err.starts_with("c.json: ") && err.contains(word), "{err}");
        }
        // The paper's ward (docs/model.md §1.3): a model with copies or
        // durations does not fit it.
        let err = PatientCard::new(c.ward.clone(), 1, model, c.health_uniforms.clone(), f)
            .expect_err("the paper's ward")
            .to_string();
        assert!(err.contains("field `model.durations`"), "{err}");
    }

    #[test]
    fn a_card_reads_back_bit_for_bit() {
        let c = card();
        let text = c.to_json();
        let back = PatientCard::parse(&text, Path::new("c.json")).expect("parses");
        assert_eq!(back, c);
        for (a, b) in back.health_uniforms.iter().zip(&c.health_uniforms) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        for (ra, rb) in back
            .model
            .health
            .weights
            .iter()
            .zip(&c.model.health.weights)
        {
            for (a, b) in ra.iter().zip(rb) {
                assert_eq!(a.to_bits(), b.to_bits());
            }
        }
        assert_eq!(back.to_json(), text);
        assert!(!text.contains("seed"), "{text}");
    }

    /// A calibrated card carries its table, reads back to the same bits,
    /// and plans with it; a table that does not fit is refused, naming it.
    #[test]
    fn calibrated_cards_carry_their_table() {
        let table: Vec<Vec<[f64; 3]>> = (0..4)
            .map(|t| {
                (0..5)
                    .map(|s| [0.1 * t as f64, 0.05 * s as f64, 0.3])
                    .collect()
            })
            .collect();
        let c = card()
            .with_beliefs(BeliefMode::Calibrated, table.clone(), Path::new("c.json"))
            .expect("valid");
        let text = c.to_json();
        assert!(text.contains("\"beliefs\": \"calibrated\""), "{text}");
        let back = PatientCard::parse(&text, Path::new("c.json")).expect("parses");
        assert_eq!(back, c);
        // It plans with the table, not with the model's own belief.
        let mut t = ObtentionTable::of_model(&c.model);
        t.by_step = table.clone();
        let own = Policy::solve_with(&c.model, 4, &t);
        let s = ResourceState::START;
        let h = protocol::Health::Sick;
        assert_eq!(back.solve().value(0, h, s), own.value(0, h, s));
        let paper = Policy::solve(&c.model, 4);
        let solved = back.solve();
        let differs = (0..4).any(|t| {
            protocol::Health::ALL.into_iter().any(|h| {
                ResourceState::all(2).any(|s| solved.value(t, h, s) != paper.value(t, h, s))
            })
        });
        assert!(differs, "the calibrated table changes the plan");
        // A paper card reads as before: no field for the modes.
        assert!(!card().to_json().contains("beliefs"));
        let bad: Vec<(PatientCard, &str)> = vec![
            (
                PatientCard {
                    calibrated: Vec::new(),
                    ..c.clone()
                },
                "missing",
            ),
            (
                PatientCard {
                    beliefs: BeliefMode::Learned,
                    ..c.clone()
                },
                "only \"calibrated\" reads one",
            ),
            (
                PatientCard {
                    calibrated: table[..3].to_vec(),
                    ..c.clone()
                },
                "3 steps, but the ward's horizon is 4",
            ),
            (
                PatientCard {
                    calibrated: {
                        let mut t = table.clone();
                        t[2][1][0] = 1.5;
                        t
                    },
                    ..c.clone()
                },
                "`calibrated[2][1][0]`",
            ),
        ];
        for (card, word) in bad {
            let e = PatientCard::parse(&card.to_json(), Path::new("c.json"))
                .expect_err(word)
                .to_string();
            assert!(e.contains(word) && e.contains("c.json"), "{e}");
        }
    }

    #[test]
    fn bad_cards_name_the_field_and_the_value() {
        let good = card().to_json();
        let cases: &[(&str, &str, &str)] = &[
            (
                "\"patient\": 1",
                "\"patient\": 3",
                "field `patient`: 3 is out of range",
            ),
            (
                "\"condition\": 1",
                "\"condition\": 1, \"seed\": 5",
                "field `model.seed`: unknown field `seed`",
            ),
            (
                "\"patient\": 1",
                "\"patient\": 1, \"seed\": 5",
                "unknown field `seed`",
            ),
            (
                "\"criticality\": 1.5",
                "\"criticality\": -1.0",
                "field `model.criticality`: -1",
            ),
            (
                "\"criticality\": 1.5",
                "\"criticality\": \"high\"",
                "field `model.criticality`: invalid type",
            ),
            (
                "0.30000000000000004",
                "1.0",
                "field `health_uniforms[0]`: 1 is not in [0, 1)",
            ),
            (
                "0.30000000000000004,",
                "",
                "field `health_uniforms`: 3 values, but the ward's horizon is 4",
            ),
            ("0.7", "0.8", "field `model.health.weights[0]`"),
            ("\"horizon\": 4", "\"horizon\": 5", "field `ward.digest`"),
            (
                "\"format\": \"aucmdp-patient-card\"",
                "\"format\": \"aucmdp-ward\"",
                "field `format`",
            ),
            (
                "\"version\": 2,\n  \"ward\"",
                "\"version\": 1,\n  \"ward\"",
                "field `version`: 1, but this build reads version 2",
            ),
            ("-10.0", "-11.0", "field `rewards`"),
            ("0.9", "1.5", "field `model.obtention.p[0]`: 1.5"),
        ];
        for (from, to, word) in cases {
            assert!(good.contains(from), "{from} not in {good}");
            let text = good.replacen(from, to, 1);
            let msg = PatientCard::parse(&text, Path::new("c.json"))
                .expect_err(to)
                .to_string();
            assert!(msg.starts_with("c.json: "), "{msg}");
            assert!(msg.contains(word), "{to}: {msg}");
        }
    }

    #[test]
    fn models_are_checked_against_the_run() {
        let m = card().model;
        let cases: &[(u32, u32, Vec<u32>, &str)] = &[
            (
                4,
                3,
                vec![2, 0, 1, 3],
                "4 resources, but the run's pathway length is 3",
            ),
            (4, 3, vec![], "0 resources"),
            (2, 2, vec![2, 0], "pathway[0]"),
            (4, 2, vec![1, 1], "listed twice"),
        ];
        for (mm, k, pathway, word) in cases {
            let mut model = m.clone();
            model.pathway = pathway.clone();
            let (field, message) = check_model(&model, *mm, *k).expect_err(word);
            assert!(
                format!("{field}: {message}").contains(word),
                "{field}: {message}"
            );
        }
        assert_eq!(check_model(&m, 4, 2), Ok(()));
    }
}

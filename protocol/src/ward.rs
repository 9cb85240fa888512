//! The ward: the public facts of one run, which the auctioneer and every
//! agent of the run share. No model, no seed, nothing private: the
//! auctioneer is started from the ward file alone (`DIR/ward.json`, written
//! by `scenario deploy`), and every patient card carries a copy of it.
//!
//! ```json
//! {"format": "aucmdp-ward", "version": 2, "run": "demo", "scenario": "demo",
//!  "draw": 0, "trial": 0, "patients": 10, "resources": 4,
//!  "pathway_length": 4, "horizon": 100, "mechanism": "regret-iterative",
//!  "digest": "sha256:5b1e..."}
//! ```
//!
//! The digest is SHA-256 over the ward's other fields, written one per line
//! as `name=value` after the line `aucmdp-ward/1` ([`Ward::compute_digest`]).
//! `scenario`, `draw` and `trial` name the trial the cards were drawn for
//! (public: without the seed they give nothing away), so that a card of
//! another draw or trial of the same sizes is refused too. Agents register with it instead of the
//! scenario's seed, so that the auctioneer refuses an agent deployed for
//! another ward without either side revealing anything private.

use crate::input::{from_json, InputError};
use crate::keys::RunId;
use crate::prices::{PriceSettings, MAX_PRICE_CELLS};
use crate::wire::RunCheck;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::Path;

/// The `format` field of a ward file.
pub const WARD_FORMAT: &str = "aucmdp-ward";
/// The ward file's format version.
pub const WARD_VERSION: u32 = 2;

/// The most patients, and the most resources, a ward may have: a ward file
/// cannot make a process allocate without bound.
pub const MAX_WARD_SIZE: u32 = 100_000;
/// The longest scenario name a ward may carry.
pub const MAX_SCENARIO_NAME: usize = 128;

/// A run's public facts, validated.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Ward {
    pub run: RunId,
    /// The scenario's name, and the draw and trial the cards are of.
    pub scenario: String,
    pub draw: u32,
    pub trial: u32,
    pub patients: u32,
    pub resources: u32,
    pub pathway_length: u32,
    pub horizon: u32,
    /// The mechanism's name (the auctioneer checks that it knows it).
    pub mechanism: String,
    /// Beyond the paper (docs/model.md "Wards beyond the paper"): per
    /// resource its copies and the steps a use takes, and per patient its
    /// arrival step. Empty: the paper's (docs/model.md §1.3: one copy, one
    /// step, everyone at step 0); a list of all ones (all zeros) is stored empty, so that a ward
    /// has one form and one digest.
    pub copies: Vec<u32>,
    pub durations: Vec<u32>,
    pub arrivals: Vec<u32>,
    /// `beliefs = "priced"` with a mechanism that reads the bids' amounts:
    /// how the auctioneer solves the prices (docs/network.md "Prices").
    /// `None`: no prices are solved.
    pub priced: Option<PriceSettings>,
    /// `sha256:` and 64 hex digits; see [`Ward::compute_digest`].
    pub digest: String,
}

/// The ward as it is written, before validation.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WardFile {
    pub format: String,
    pub version: u32,
    pub run: String,
    pub scenario: String,
    pub draw: u32,
    pub trial: u32,
    pub patients: u32,
    pub resources: u32,
    pub pathway_length: u32,
    pub horizon: u32,
    pub mechanism: String,
    /// Absent (and not written) on the paper's ward (docs/model.md §1.3),
    /// so that its file, and its
    /// digest, read as before.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub copies: Vec<u32>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub durations: Vec<u32>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub arrivals: Vec<u32>,
    /// Absent (and not written) unless the run solves prices.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub priced: Option<PriceSettings>,
    pub digest: String,
}

/// The longest pathway a ward may have: a patient's resource state holds
/// its positions as a 64-bit set.
pub const MAX_PATHWAY_LENGTH: u32 = 64;

/// The longest use of a resource, in steps (a use's steps left are a
/// `u16` in the patient's state).
pub const MAX_DURATION: u32 = u16::MAX as u32;

/// The longest run a ward may describe (its last arrival plus the
/// horizon), in steps.
pub const MAX_RUN_STEPS: u32 = 10_000_000;

/// Whether a patient arriving at step `arrival` is due at run step `t`:
/// `arrival <= t < arrival + horizon` (docs/model.md "Arrivals over time").
/// The one statement of the rule: the auctioneer, the collector, replay,
/// the patients (`agent::Patient::is_due`), the simulator and the planners
/// all call it.
pub fn is_due_at(arrival: u32, horizon: u32, t: u32) -> bool {
    t >= arrival && t - arrival < horizon
}

/// Whether that patient's own horizon ended before run step `t`: arrived,
/// and no longer due. Before its arrival a patient has not ended.
pub fn has_ended_at(arrival: u32, horizon: u32, t: u32) -> bool {
    t >= arrival && !is_due_at(arrival, horizon, t)
}

impl Ward {
    /// A ward from its facts, with its digest computed. Errors name the
    /// field as it is named in the file.
    pub fn new(
        run: RunId,
        patients: u32,
        resources: u32,
        pathway_length: u32,
        horizon: u32,
        mechanism: &str,
    ) -> Result<Ward, (&'static str, String)> {
        for (field, v) in [
            ("patients", patients),
            ("resources", resources),
            ("pathway_length", pathway_length),
            ("horizon", horizon),
        ] {
            if v == 0 {
                return Err((field, "expected at least 1, found 0".to_string()));
            }
        }
        for (field, v) in [("patients", patients), ("resources", resources)] {
            if v > MAX_WARD_SIZE {
                return Err((
                    field,
                    format!("{v} is more than this build's limit of {MAX_WARD_SIZE}"),
                ));
            }
        }
        if pathway_length > MAX_PATHWAY_LENGTH {
            return Err((
                "pathway_length",
                format!("{pathway_length} is more than this build's limit of {MAX_PATHWAY_LENGTH}"),
            ));
        }
        if pathway_length > resources {
            return Err((
                "pathway_length",
                format!("{pathway_length} is larger than the number of resources {resources}"),
            ));
        }
        if mechanism.is_empty()
            || !mechanism
                .chars()
                .all(|c| c.is_ascii_lowercase() || c == '-')
        {
            return Err((
                "mechanism",
                format!("\"{mechanism}\" is not a mechanism name"),
            ));
        }
        let mut ward = Ward {
            run,
            scenario: String::new(),
            draw: 0,
            trial: 0,
            patients,
            resources,
            pathway_length,
            horizon,
            mechanism: mechanism.to_string(),
            copies: Vec::new(),
            durations: Vec::new(),
            arrivals: Vec::new(),
            priced: None,
            digest: String::new(),
        };
        ward.digest = ward.compute_digest();
        Ok(ward)
    }

    /// The same ward with resources of several copies and uses of several
    /// steps (one value per resource; empty: the paper's one and one,
    /// docs/model.md §10.1) and
    /// patients arriving at the given steps (one per patient,
    /// nondecreasing; empty: all at step 0). Errors name the field.
    pub fn with_ward(
        mut self,
        copies: Vec<u32>,
        durations: Vec<u32>,
        arrivals: Vec<u32>,
    ) -> Result<Ward, (&'static str, String)> {
        let m = self.resources as usize;
        for (field, values) in [("copies", &copies), ("durations", &durations)] {
            if !values.is_empty() && values.len() != m {
                return Err((
                    field,
                    format!(
                        "{} values, but the ward has {m} resources (one each)",
                        values.len()
                    ),
                ));
            }
            if let Some((r, _)) = values.iter().enumerate().find(|(_, &v)| v == 0) {
                return Err((field, format!("resource {r} has 0, expected at least 1")));
            }
        }
        if let Some((r, d)) = durations
            .iter()
            .enumerate()
            .find(|(_, &d)| d > MAX_DURATION)
        {
            return Err((
                "durations",
                format!("resource {r} takes {d} steps, more than the limit of {MAX_DURATION}"),
            ));
        }
        let n = self.patients as usize;
        if !arrivals.is_empty() && arrivals.len() != n {
            return Err((
                "arrivals",
                format!(
                    "{} values, but the ward has {n} patients (one each)",
                    arrivals.len()
                ),
            ));
        }
        if let Some(i) = arrivals.windows(2).position(|w| w[1] < w[0]) {
            return Err((
                "arrivals",
                format!(
                    "patient {} arrives at step {}, before patient {i} at step {}: arrivals are in patient order",
                    i + 1,
                    arrivals[i + 1],
                    arrivals[i]
                ),
            ));
        }
        let last = arrivals.last().copied().unwrap_or(0);
        if u64::from(last) + u64::from(self.horizon) > u64::from(MAX_RUN_STEPS) {
            return Err((
                "arrivals",
                format!(
                    "the last arrival at step {last} and a horizon of {} make a run longer than the limit of {MAX_RUN_STEPS} steps",
                    self.horizon
                ),
            ));
        }
        let normal = |v: Vec<u32>, default: u32| {
            if v.iter().all(|&x| x == default) {
                Vec::new()
            } else {
                v
            }
        };
        self.copies = normal(copies, 1);
        self.durations = normal(durations, 1);
        self.arrivals = normal(arrivals, 0);
        self.digest = self.compute_digest();
        Ok(self)
    }

    /// The same ward with the prices solved as `settings` say (`None`: no
    /// prices). Errors name the field.
    pub fn with_prices(
        mut self,
        settings: Option<PriceSettings>,
    ) -> Result<Ward, (&'static str, String)> {
        if let Some(s) = &settings {
            if let Some(bad) = s.invalid() {
                return Err(("priced", bad));
            }
            // One round's prices cover every step of the run from step 0
            // on and go out in one message.
            let cells = u64::from(self.run_steps()) * u64::from(self.resources);
            if cells > MAX_PRICE_CELLS as u64 {
                return Err((
                    "priced",
                    format!(
                        "{} steps x {} resources make {cells} prices per round, more than the limit of {MAX_PRICE_CELLS} one message carries",
                        self.run_steps(),
                        self.resources
                    ),
                ));
            }
        }
        self.priced = settings;
        self.digest = self.compute_digest();
        Ok(self)
    }

    /// Whether this is the paper's ward (docs/model.md §1.3): one copy, one
    /// step, everyone at 0.
    pub fn is_spec(&self) -> bool {
        self.copies.is_empty() && self.durations.is_empty() && self.arrivals.is_empty()
    }

    /// Resource `r`'s copies.
    pub fn copies_of(&self, r: u32) -> u32 {
        self.copies.get(r as usize).copied().unwrap_or(1)
    }

    /// The steps a use of resource `r` takes.
    pub fn duration_of(&self, r: u32) -> u32 {
        self.durations.get(r as usize).copied().unwrap_or(1)
    }

    /// Patient `p`'s arrival step.
    pub fn arrival_of(&self, p: u32) -> u32 {
        self.arrivals.get(p as usize).copied().unwrap_or(0)
    }

    /// Whether patient `p` is due at run step `t`: one of the ward's
    /// patients, arrived, and within its own horizon ([`is_due_at`]).
    pub fn is_due(&self, p: u32, t: u32) -> bool {
        p < self.patients && is_due_at(self.arrival_of(p), self.horizon, t)
    }

    /// Every resource's copies (all ones on the paper's ward,
    /// docs/model.md §10.1).
    pub fn all_copies(&self) -> Vec<u32> {
        (0..self.resources).map(|r| self.copies_of(r)).collect()
    }

    /// The steps of the run: the last arrival plus the horizon, each
    /// patient's own (the horizon on the paper's ward, docs/model.md §10.6).
    pub fn run_steps(&self) -> u32 {
        self.arrivals.last().copied().unwrap_or(0) + self.horizon
    }

    /// The same ward, for draw `draw` and trial `trial` of scenario
    /// `scenario`.
    pub fn for_trial(
        mut self,
        scenario: &str,
        draw: u32,
        trial: u32,
    ) -> Result<Ward, (&'static str, String)> {
        if scenario.chars().count() > MAX_SCENARIO_NAME || scenario.chars().any(char::is_control) {
            return Err((
                "scenario",
                format!(
                    "{scenario:?}: at most {MAX_SCENARIO_NAME} characters, none a control character"
                ),
            ));
        }
        self.scenario = scenario.to_string();
        self.draw = draw;
        self.trial = trial;
        self.digest = self.compute_digest();
        Ok(self)
    }

    /// SHA-256 over every field but the digest, as `sha256:<hex>`. The
    /// lists beyond the paper's ward add a line each (`copies=2,1`) only
    /// when they are not empty, so that the paper's ward (docs/model.md
    /// §1.3) keeps its digest.
    pub fn compute_digest(&self) -> String {
        let mut text = format!(
            "{WARD_FORMAT}/1\nrun={}\nscenario={}\ndraw={}\ntrial={}\npatients={}\nresources={}\npathway_length={}\nhorizon={}\nmechanism={}\n",
            self.run, self.scenario, self.draw, self.trial, self.patients, self.resources, self.pathway_length, self.horizon, self.mechanism
        );
        for (name, values) in [
            ("copies", &self.copies),
            ("durations", &self.durations),
            ("arrivals", &self.arrivals),
        ] {
            if !values.is_empty() {
                let list: Vec<String> = values.iter().map(u32::to_string).collect();
                text.push_str(&format!("{name}={}\n", list.join(",")));
            }
        }
        if let Some(p) = &self.priced {
            // `{:?}` of an f64 is its shortest exact form: one value, one
            // line.
            text.push_str(&format!(
                "priced={},{},{:?},{}\n",
                p.every,
                p.rounds,
                p.step,
                p.plan.name()
            ));
        }
        let hash = Sha256::digest(text.as_bytes());
        let hex: String = hash.iter().map(|b| format!("{b:02x}")).collect();
        format!("sha256:{hex}")
    }

    /// The digest's 32 bytes, as the wire carries them.
    pub fn digest_bytes(&self) -> [u8; 32] {
        let mut out = [0u8; 32];
        let hex = self.digest.strip_prefix("sha256:").unwrap_or("");
        for (i, byte) in out.iter_mut().enumerate() {
            *byte = hex
                .get(2 * i..2 * i + 2)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .unwrap_or(0);
        }
        out
    }

    /// What an agent registers with and the auctioneer checks it against.
    pub fn check(&self) -> RunCheck {
        RunCheck {
            ward: self.digest_bytes(),
            patients: self.patients,
            resources: self.resources,
            pathway_length: self.pathway_length,
            horizon: self.horizon,
        }
    }

    /// The ward as it is written.
    pub fn to_file(&self) -> WardFile {
        WardFile {
            format: WARD_FORMAT.to_string(),
            version: WARD_VERSION,
            run: self.run.to_string(),
            scenario: self.scenario.clone(),
            draw: self.draw,
            trial: self.trial,
            patients: self.patients,
            resources: self.resources,
            pathway_length: self.pathway_length,
            horizon: self.horizon,
            mechanism: self.mechanism.clone(),
            copies: self.copies.clone(),
            durations: self.durations.clone(),
            arrivals: self.arrivals.clone(),
            priced: self.priced,
            digest: self.digest.clone(),
        }
    }

    /// Pretty JSON, with a final newline.
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(&self.to_file()).unwrap_or_default();
        s.push('\n');
        s
    }

    /// Validates a written ward; errors name `file` and the field.
    pub fn from_file(raw: WardFile, file: &Path) -> Result<Ward, InputError> {
        if raw.format != WARD_FORMAT {
            return Err(InputError::field(
                file,
                "format",
                format!("\"{}\", expected \"{WARD_FORMAT}\"", raw.format),
            ));
        }
        if raw.version != WARD_VERSION {
            return Err(InputError::field(
                file,
                "version",
                format!(
                    "{}, but this build reads version {WARD_VERSION}",
                    raw.version
                ),
            ));
        }
        let run =
            RunId::new(&raw.run).map_err(|e| InputError::field(file, "run", e.to_string()))?;
        let ward = Ward::new(
            run,
            raw.patients,
            raw.resources,
            raw.pathway_length,
            raw.horizon,
            &raw.mechanism,
        )
        .and_then(|w| w.for_trial(&raw.scenario, raw.draw, raw.trial))
        .and_then(|w| w.with_ward(raw.copies, raw.durations, raw.arrivals))
        .and_then(|w| w.with_prices(raw.priced))
        .map_err(|(field, message)| InputError::field(file, field, message))?;
        if raw.digest != ward.digest {
            return Err(InputError::field(
                file,
                "digest",
                format!(
                    "\"{}\" does not match the ward's fields, whose digest is \"{}\": the file was edited or damaged",
                    raw.digest, ward.digest
                ),
            ));
        }
        Ok(ward)
    }

    /// Parses and validates ward text.
    pub fn parse(text: &str, file: &Path) -> Result<Ward, InputError> {
        Ward::from_file(from_json(text, file)?, file)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ward() -> Ward {
        Ward::new(
            RunId::new("demo").expect("run"),
            10,
            4,
            4,
            100,
            "regret-iterative",
        )
        .and_then(|w| w.for_trial("demo", 2, 3))
        .expect("valid")
    }

    /// Due from its arrival for `horizon` steps, and only the ward's own
    /// patients: the one rule the auctioneer and the collector read.
    #[test]
    fn a_patient_is_due_from_its_arrival_for_its_horizon() {
        let mut w = ward();
        w.arrivals = (0..10).map(|p| if p < 5 { 0 } else { 7 }).collect();
        // (patient, step, due)
        for (p, t, due) in [
            (0, 0, true),
            (0, 99, true),
            (0, 100, false),
            (5, 6, false),
            (5, 7, true),
            (5, 106, true),
            (5, 107, false),
            (10, 7, false),
            (u32::MAX, 0, false),
        ] {
            assert_eq!(w.is_due(p, t), due, "patient {p} at step {t}");
        }
        assert!(!is_due_at(u32::MAX, 100, 5));
        assert!(is_due_at(u32::MAX - 1, 100, u32::MAX));
    }

    #[test]
    fn a_ward_round_trips_and_its_digest_binds_every_field() {
        let w = ward();
        let f = Path::new("ward.json");
        assert_eq!(Ward::parse(&w.to_json(), f), Ok(w.clone()));
        assert!(w.digest.starts_with("sha256:") && w.digest.len() == 7 + 64);
        // Pinned: the digest is part of every card and registration.
        assert_eq!(
            w.digest,
            "sha256:".to_string()
                + &Sha256::digest(
                    b"aucmdp-ward/1\nrun=demo\nscenario=demo\ndraw=2\ntrial=3\npatients=10\nresources=4\npathway_length=4\nhorizon=100\nmechanism=regret-iterative\n"
                )
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect::<String>()
        );
        let changes: [fn(&mut Ward); 4] = [
            |w| w.horizon = 101,
            |w| w.draw = 0,
            |w| w.trial = 0,
            |w| w.scenario = "other".to_string(),
        ];
        for change in changes {
            let mut other = w.clone();
            change(&mut other);
            assert_ne!(other.compute_digest(), w.digest);
        }
        assert_ne!(w.check().ward, [0; 32]);
    }

    /// A ward beyond the paper's writes its lists, reads back, and binds
    /// each of them in its digest; the paper's ward (docs/model.md §1.3)
    /// writes none of them, and a list of defaults is the paper's ward,
    /// digest and all.
    #[test]
    fn a_priced_ward_round_trips_and_binds_its_settings() {
        let f = Path::new("ward.json");
        let spec = ward();
        assert!(!spec.to_json().contains("priced"));
        let settings = PriceSettings {
            every: 5,
            rounds: 12,
            step: 0.1,
            plan: crate::prices::Plan::Belief,
        };
        let priced = spec.clone().with_prices(Some(settings)).expect("valid");
        assert_ne!(priced.digest, spec.digest);
        assert_eq!(Ward::parse(&priced.to_json(), f), Ok(priced.clone()));
        let mut other = priced.clone();
        other.priced = Some(PriceSettings {
            step: 0.2,
            ..settings
        });
        assert_ne!(other.compute_digest(), priced.digest);
        let bad = spec
            .clone()
            .with_prices(Some(PriceSettings {
                rounds: 0,
                ..settings
            }))
            .expect_err("no rounds");
        assert_eq!(bad.0, "priced");
        assert!(bad.1.starts_with("rounds = 0"), "{}", bad.1);
        // A run too long for one message of prices is refused by name.
        let long = Ward::new(
            RunId::new("r").expect("run"),
            2,
            100,
            4,
            100,
            "regret-iterative",
        )
        .expect("ward")
        .with_prices(Some(settings))
        .expect_err("too many prices");
        assert!(long.1.contains("10000 prices per round"), "{}", long.1);
    }

    #[test]
    fn a_ward_beyond_the_papers_round_trips_and_binds_its_lists() {
        let f = Path::new("ward.json");
        let spec = ward();
        let text = spec.to_json();
        for name in ["copies", "durations", "arrivals"] {
            assert!(!text.contains(name), "{text}");
        }
        let beyond = spec
            .clone()
            .with_ward(
                vec![2, 1, 1, 1],
                vec![1, 3, 1, 2],
                vec![0, 0, 1, 1, 2, 4, 4, 4, 9, 9],
            )
            .expect("valid");
        assert!(!beyond.is_spec());
        assert_eq!(beyond.run_steps(), 9 + 100);
        assert_eq!(beyond.all_copies(), vec![2, 1, 1, 1]);
        assert_eq!((beyond.duration_of(1), beyond.arrival_of(8)), (3, 9));
        assert_eq!(Ward::parse(&beyond.to_json(), f), Ok(beyond.clone()));
        assert_ne!(beyond.digest, spec.digest);
        let defaults = spec
            .clone()
            .with_ward(vec![1; 4], vec![1; 4], vec![0; 10])
            .expect("valid");
        assert_eq!(defaults, spec);
        let changes: [fn(&mut Ward); 3] = [
            |w| w.copies[0] = 3,
            |w| w.durations[3] = 1,
            |w| w.arrivals[9] = 10,
        ];
        for change in changes {
            let mut other = beyond.clone();
            change(&mut other);
            assert_ne!(other.compute_digest(), beyond.digest);
        }
        let cases: &[(&str, &str, &str)] = &[
            (
                "\"copies\": [\n    2,",
                "\"copies\": [\n    0,",
                "field `copies`: resource 0 has 0",
            ),
            (
                "\"durations\": [\n    1,",
                "\"durations\": [\n    70000,",
                "field `durations`: resource 0 takes 70000 steps",
            ),
            (
                "\"copies\": [\n    2,",
                "\"copies\": [\n    2, 2,",
                "field `copies`: 5 values, but the ward has 4 resources",
            ),
            (
                "\"arrivals\": [\n    0,",
                "\"arrivals\": [\n    5,",
                "field `arrivals`: patient 1 arrives at step 0, before patient 0 at step 5",
            ),
            (
                "\"arrivals\": [\n    0,",
                "\"arrivals\": [\n",
                "field `arrivals`: 9 values, but the ward has 10 patients",
            ),
            ("    9\n  ],", "    4294967295\n  ],", "field `arrivals`"),
            (
                "\"copies\": [\n    2,",
                "\"copies\": [\n    3,",
                "field `digest`",
            ),
        ];
        let good = beyond.to_json();
        for (from, to, word) in cases {
            assert!(good.contains(from), "{from}: {good}");
            let msg = Ward::parse(&good.replacen(from, to, 1), f)
                .expect_err(to)
                .to_string();
            assert!(msg.contains(word), "{to}: {msg}");
        }
    }

    #[test]
    fn bad_wards_name_the_field_and_the_value() {
        let good = ward().to_json();
        let f = Path::new("w.json");
        let cases: &[(&str, &str, &str)] = &[
            (
                "\"patients\": 10",
                "\"patients\": 0",
                "field `patients`: expected at least 1, found 0",
            ),
            (
                "\"pathway_length\": 4",
                "\"pathway_length\": 5",
                "field `pathway_length`: 5 is larger",
            ),
            (
                "\"pathway_length\": 4",
                "\"pathway_length\": 65",
                "field `pathway_length`: 65 is more than this build's limit of 64",
            ),
            ("\"horizon\": 100", "\"horizon\": 99", "field `digest`"),
            (
                "\"run\": \"demo\"",
                "\"run\": \"a/b\"",
                "field `run`: run id \"a/b\"",
            ),
            ("\"version\": 2", "\"version\": 7", "field `version`: 7"),
            (
                "\"format\": \"aucmdp-ward\"",
                "\"format\": \"x\"",
                "field `format`: \"x\"",
            ),
            (
                "\"patients\": 10",
                "\"patients\": -1",
                "field `patients`: invalid value",
            ),
            (
                "\"patients\": 10",
                "\"patients\": 10, \"seed\": 1",
                "unknown field `seed`",
            ),
            (
                "\"mechanism\": \"regret-iterative\"",
                "\"mechanism\": \"A B\"",
                "field `mechanism`",
            ),
            (
                "\"patients\": 10",
                "\"patients\": 4000000000",
                "field `patients`: 4000000000 is more than",
            ),
            ("\"draw\": 2", "\"draw\": 1", "field `digest`"),
            (
                "\"scenario\": \"demo\"",
                "\"scenario\": \"a\\u0007b\"",
                "field `scenario`",
            ),
        ];
        for (from, to, word) in cases {
            assert!(good.contains(from), "{from}");
            let text = good.replace(from, to);
            let msg = Ward::parse(&text, f).expect_err(to).to_string();
            assert!(msg.starts_with("w.json: "), "{msg}");
            assert!(msg.contains(word), "{to}: {msg}");
        }
    }
}

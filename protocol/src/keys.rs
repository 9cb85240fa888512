//! Every key expression of a run, built in one place.
//!
//! A run lives under `aucmdp/<run>/`:
//!
//! | key | from | to | carries |
//! |---|---|---|---|
//! | `aucmdp/<run>/announce` | auctioneer | agents | [`Announce`], then [`Finish`] |
//! | `aucmdp/<run>/alloc` | auctioneer | agents | [`Allocation`] |
//! | `aucmdp/<run>/bid/<patient>` | agent | auctioneer | [`Answer`] |
//! | `aucmdp/<run>/prices` | auctioneer | agents | [`PriceRound`] |
//! | `aucmdp/<run>/demand/<patient>` | agent | auctioneer | [`Demand`] |
//! | `aucmdp/<run>/report/<patient>` | agent | auctioneer, statistics | [`Report`] |
//! | `aucmdp/<run>/register/<patient>` | agent | auctioneer (queryable) | [`Register`] -> [`Registration`] |
//! | `aucmdp/<run>/handover/<patient>` | agent | statistics collector (queryable) | [`Handover`] -> [`Collected`] |
//! | `aucmdp/<run>/status` | the observer | auctioneer (queryable) | JSON [`Status`] |
//! | `aucmdp/<run>/live/agent/<patient>` | agent | liveliness token | |
//! | `aucmdp/<run>/live/auctioneer` | auctioneer | liveliness token | |
//! | `aucmdp/<run>/live/collector` | statistics collector | liveliness token | |
//!
//! `<patient>` is the decimal index without leading zeros, so that one patient
//! has exactly one key.
//!
//! [`Announce`]: crate::wire::Announce
//! [`Finish`]: crate::wire::Finish
//! [`Allocation`]: crate::wire::Allocation
//! [`Answer`]: crate::wire::Answer
//! [`PriceRound`]: crate::wire::PriceRound
//! [`Demand`]: crate::wire::Demand
//! [`Report`]: crate::wire::Report
//! [`Register`]: crate::wire::Register
//! [`Handover`]: crate::wire::Handover
//! [`Collected`]: crate::wire::Collected
//! [`Registration`]: crate::wire::Registration
//! [`Status`]: crate::wire::Status

use crate::PatientId;
use std::fmt;

/// The first chunk of every key of this system.
pub const ROOT: &str = "aucmdp";

/// The longest run id accepted.
pub const MAX_RUN_ID_LEN: usize = 64;

/// A validated run id: 1 to 64 characters from `A-Z a-z 0-9 - _ .`, so that
/// it is exactly one key chunk with no wildcard or special character.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct RunId(String);

/// Why a run id was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RunIdError {
    #[error("run id is empty")]
    Empty,
    #[error("run id \"{run}\" has {len} characters, more than {MAX_RUN_ID_LEN}")]
    TooLong { run: String, len: usize },
    #[error(
        "run id \"{run}\" has the character {found:?}; use only letters, digits, '-', '_' and '.'"
    )]
    BadCharacter { run: String, found: char },
}

impl RunId {
    pub fn new(run: &str) -> Result<RunId, RunIdError> {
        if run.is_empty() {
            return Err(RunIdError::Empty);
        }
        let len = run.chars().count();
        if len > MAX_RUN_ID_LEN {
            return Err(RunIdError::TooLong {
                run: run.to_string(),
                len,
            });
        }
        if let Some(found) = run
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')))
        {
            return Err(RunIdError::BadCharacter {
                run: run.to_string(),
                found,
            });
        }
        Ok(RunId(run.to_string()))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::str::FromStr for RunId {
    type Err = RunIdError;
    fn from_str(s: &str) -> Result<RunId, RunIdError> {
        RunId::new(s)
    }
}

/// The keys of one run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Keys {
    /// `aucmdp/<run>`.
    prefix: String,
}

/// The per-patient key families, for [`Keys::patient_of`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    Bid,
    Demand,
    Report,
    Register,
    Handover,
    AgentToken,
}

impl Family {
    /// The family's name in messages: `bid`, `report`, ...
    pub fn name(self) -> &'static str {
        match self {
            Family::AgentToken => "token",
            other => other.infix(),
        }
    }

    fn infix(self) -> &'static str {
        match self {
            Family::Bid => "bid",
            Family::Demand => "demand",
            Family::Report => "report",
            Family::Register => "register",
            Family::Handover => "handover",
            Family::AgentToken => "live/agent",
        }
    }
}

impl Keys {
    pub fn new(run: &RunId) -> Keys {
        Keys {
            prefix: format!("{ROOT}/{run}"),
        }
    }

    /// `aucmdp/<run>`.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    pub fn announce(&self) -> String {
        format!("{}/announce", self.prefix)
    }

    pub fn alloc(&self) -> String {
        format!("{}/alloc", self.prefix)
    }

    /// The public market statistics, after each step.
    pub fn market(&self) -> String {
        format!("{}/market", self.prefix)
    }

    /// The rounds and the result of each solve of the prices
    /// (`beliefs = "priced"`), public.
    pub fn prices(&self) -> String {
        format!("{}/prices", self.prefix)
    }

    /// Patient `patient`'s answers to the price rounds: only its agent
    /// writes it, only the auctioneer reads it.
    pub fn demand(&self, patient: PatientId) -> String {
        self.patient_key(Family::Demand, patient)
    }

    /// Every patient's demand key.
    pub fn demands(&self) -> String {
        self.family_wildcard(Family::Demand)
    }

    /// Patient `patient`'s registration key: only its agent queries it.
    pub fn register(&self, patient: PatientId) -> String {
        self.patient_key(Family::Register, patient)
    }

    /// Every patient's registration key, which the auctioneer answers.
    pub fn registrations(&self) -> String {
        self.family_wildcard(Family::Register)
    }

    pub fn status(&self) -> String {
        format!("{}/status", self.prefix)
    }

    fn patient_key(&self, family: Family, patient: PatientId) -> String {
        format!("{}/{}/{patient}", self.prefix, family.infix())
    }

    /// Every patient's key of `family`: `aucmdp/<run>/<family>/*`.
    pub fn family_wildcard(&self, family: Family) -> String {
        format!("{}/{}/*", self.prefix, family.infix())
    }

    pub fn bid(&self, patient: PatientId) -> String {
        self.patient_key(Family::Bid, patient)
    }

    /// Every patient's bid key.
    pub fn bids(&self) -> String {
        self.family_wildcard(Family::Bid)
    }

    pub fn report(&self, patient: PatientId) -> String {
        self.patient_key(Family::Report, patient)
    }

    /// Every patient's report key.
    pub fn reports(&self) -> String {
        self.family_wildcard(Family::Report)
    }

    pub fn agent_token(&self, patient: PatientId) -> String {
        self.patient_key(Family::AgentToken, patient)
    }

    /// Every agent's liveliness token.
    pub fn agent_tokens(&self) -> String {
        self.family_wildcard(Family::AgentToken)
    }

    pub fn auctioneer_token(&self) -> String {
        format!("{}/live/auctioneer", self.prefix)
    }

    /// Patient `patient`'s handover key: only its agent queries it, to
    /// give the statistics collector its reports at the run's end.
    pub fn handover(&self, patient: PatientId) -> String {
        self.patient_key(Family::Handover, patient)
    }

    /// Every patient's handover key, which the collector answers.
    pub fn handovers(&self) -> String {
        self.family_wildcard(Family::Handover)
    }

    pub fn collector_token(&self) -> String {
        format!("{}/live/collector", self.prefix)
    }

    /// The patient a per-patient key names, or `None` when `key` is not of
    /// `family` in this run or its last chunk is not a canonical index.
    pub fn patient_of(&self, family: Family, key: &str) -> Option<PatientId> {
        let rest = key.strip_prefix(&self.prefix)?.strip_prefix('/')?;
        let id = rest.strip_prefix(family.infix())?.strip_prefix('/')?;
        let patient: PatientId = id.parse().ok()?;
        (patient.to_string() == id).then_some(patient)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_one_plain_chunk() {
        assert!(RunId::new("demo-1_a.b").is_ok());
        let cases: &[(&str, &str)] = &[
            ("", "empty"),
            ("a/b", "'/'"),
            ("a*", "'*'"),
            ("$x", "'$'"),
            ("a b", "' '"),
        ];
        for (run, word) in cases {
            let msg = RunId::new(run).expect_err(run).to_string();
            assert!(msg.contains(word), "{run:?}: {msg}");
        }
        let long = "x".repeat(MAX_RUN_ID_LEN + 1);
        assert!(matches!(RunId::new(&long), Err(RunIdError::TooLong { .. })));
    }

    #[test]
    fn keys_are_under_the_run_prefix_and_parse_back() {
        let keys = Keys::new(&RunId::new("r1").expect("valid"));
        assert_eq!(keys.bid(7), "aucmdp/r1/bid/7");
        assert_eq!(keys.bids(), "aucmdp/r1/bid/*");
        assert_eq!(keys.alloc(), "aucmdp/r1/alloc");
        assert_eq!(keys.agent_token(3), "aucmdp/r1/live/agent/3");
        let check = |family, key: &str, expected: Option<PatientId>| {
            assert_eq!(keys.patient_of(family, key), expected, "{key}");
        };
        check(Family::Bid, "aucmdp/r1/bid/7", Some(7));
        check(Family::Report, "aucmdp/r1/report/0", Some(0));
        assert_eq!(keys.prices(), "aucmdp/r1/prices");
        assert_eq!(keys.demand(5), "aucmdp/r1/demand/5");
        assert_eq!(keys.demands(), "aucmdp/r1/demand/*");
        check(Family::Demand, "aucmdp/r1/demand/5", Some(5));
        check(Family::Demand, "aucmdp/r1/bid/5", None);
        check(Family::Register, "aucmdp/r1/register/4", Some(4));
        assert_eq!(keys.register(4), "aucmdp/r1/register/4");
        assert_eq!(keys.registrations(), "aucmdp/r1/register/*");
        assert_eq!(keys.handover(2), "aucmdp/r1/handover/2");
        assert_eq!(keys.handovers(), "aucmdp/r1/handover/*");
        check(Family::Handover, "aucmdp/r1/handover/2", Some(2));
        check(Family::Handover, "aucmdp/r1/register/2", None);
        check(Family::AgentToken, "aucmdp/r1/live/agent/12", Some(12));
        check(Family::Bid, "aucmdp/r1/bid/07", None);
        check(Family::Bid, "aucmdp/r1/bid/-1", None);
        check(Family::Bid, "aucmdp/r1/bid/99999999999", None);
        check(Family::Bid, "aucmdp/r1/report/7", None);
        check(Family::Bid, "aucmdp/r2/bid/7", None);
        check(Family::Bid, "aucmdp/r1/bid/7/x", None);
    }
}

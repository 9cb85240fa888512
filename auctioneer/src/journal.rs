//! The auctioneer's write-ahead log, as records: what each line of the log
//! holds, and the pure parser that reads a log back, validates it and says
//! where a run stands. No I/O: the service writes the records (syncing each
//! step's allocation to disk before it publishes it) and reads a log back
//! with [`Journal::parse`] when it is restarted; `scenario launch` and
//! `scenario replay` read it with the same parser.
//!
//! One log holds one run: its first line is a [`Record::Start`] naming the
//! run and its ward's digest, and a log of another run is refused. A
//! restarted auctioneer appends a [`Record::Resume`] and goes on from the
//! first step the log does not hold. A crash in the middle of a write can
//! leave a torn last line (no newline, not a record): it is dropped and
//! reported; any other line that is not a record is an error naming it.

use protocol::market::MarketStep;
use protocol::prices::Prices;
use protocol::{Grant, PatientId};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

/// The log's format, in its start record.
pub const JOURNAL_FORMAT: u32 = 1;

/// The run a log belongs to: its start record.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct StartRecord {
    pub format: u32,
    pub run: String,
    pub mechanism: String,
    pub patients: u32,
    pub resources: u32,
    pub horizon: u32,
    pub pathway_length: u32,
    /// The ward's digest, `sha256:...`.
    pub ward: String,
    /// The run's steps when patients arrive over time (the last arrival
    /// plus the horizon); absent, and not written, when it is the horizon.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_steps: Option<u32>,
    /// Per resource its copies, when some resource has more than one;
    /// absent, and not written, on the paper's ward (docs/model.md §1.3).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub copies: Vec<u32>,
}

impl StartRecord {
    /// The steps the run may log.
    pub fn steps(&self) -> u32 {
        self.run_steps.unwrap_or(self.horizon)
    }

    /// Resource `r`'s copies: how often a step may grant it.
    pub fn copies_of(&self, r: u32) -> u32 {
        self.copies.get(r as usize).copied().unwrap_or(1)
    }
}

/// One step, as it was decided: who took part, who fell silent or went
/// away in which round, and what was granted.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    pub step: u32,
    pub rounds: u32,
    /// `[patient, resource]`, sorted by patient.
    pub grants: Vec<[u32; 2]>,
    /// The patients the step's first round waited for, in order; every
    /// other patient of the ward resigned the whole step (absent, out or
    /// discharged).
    pub active: Vec<PatientId>,
    /// `[patient, round]`: silent past the round's deadline, so resigned
    /// from that round on.
    pub silent: Vec<[u32; 2]>,
    /// `[patient, round, answered]`: its liveliness token went away during
    /// the step, so it was withdrawn from that round on and granted
    /// nothing; `answered` is 1 when its answer to that round had already
    /// been taken (and so counted in the round's resolution).
    pub withdrawn: Vec<[u32; 3]>,
    pub micros: u64,
    pub first_answer_micros: u64,
    pub last_answer_micros: u64,
    /// The step's public market statistics (`protocol::market`), as
    /// published: a resumed auctioneer rebuilds the run's totals from them.
    /// Absent from logs written before they existed.
    #[serde(default)]
    pub market: MarketStep,
}

impl StepRecord {
    pub fn grants(&self) -> impl Iterator<Item = Grant> + '_ {
        self.grants
            .iter()
            .map(|&[patient, resource]| Grant { patient, resource })
    }
}

/// A solve of the prices (`beliefs = "priced"`) before step `step`'s bids,
/// written before its result is published: a resumed auctioneer publishes
/// it again rather than solve it anew, a rejoining patient bids from it,
/// and `scenario replay` solves it again from the cards and the patients
/// counted as missing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PricesRecord {
    pub step: u32,
    pub rounds: u32,
    /// The solve's result, the prices every patient plans with.
    pub prices: Prices,
    /// `[patient, round]`: a patient the round counted, in the run, whose
    /// demand did not come (its agent away or silent past the round's
    /// deadline, or its demand refused): counted as demanding nothing.
    pub missing: Vec<[u32; 2]>,
}

/// The end of the run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FinishRecord {
    pub steps: u32,
    /// Whether the run made every step it could (`false`: it was cut short,
    /// and `reason` says why).
    pub complete: bool,
    pub reason: Option<String>,
    /// `[patient, step]`: out for good (gone for longer than the grace
    /// period).
    pub departed: Vec<[u32; 2]>,
    pub dropped: u64,
    pub ignored: u64,
}

/// One line of the log.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "kebab-case")]
pub enum Record {
    Start(StartRecord),
    /// A restarted auctioneer goes on from `step`; `torn` is the byte count
    /// of a torn last line it dropped.
    Resume {
        step: u32,
        torn: Option<u64>,
    },
    Allocation(StepRecord),
    Prices(PricesRecord),
    /// A patient's liveliness token went away: it is absent (resigned)
    /// until it comes back or the grace period ends.
    Absent {
        patient: PatientId,
        step: u32,
        round: u32,
    },
    /// An absent patient's token came back: it takes part again in the
    /// step under way if that step still waits for it (back within a round
    /// deadline of going), else from the next step it is announced.
    Back {
        patient: PatientId,
        step: u32,
    },
    /// Absent for longer than the grace period: out for good.
    Departed {
        patient: PatientId,
        step: u32,
    },
    /// A report said the patient is discharged after `step`.
    Discharged {
        patient: PatientId,
        step: u32,
    },
    /// No report of the patient for `step` before the deadline.
    NoReport {
        patient: PatientId,
        step: u32,
    },
    Finish(FinishRecord),
}

impl Record {
    /// The record as one line of JSON, without the newline.
    pub fn to_line(&self) -> String {
        serde_json::to_string(self).expect("a record always serialises")
    }
}

/// Where a patient stands, from the log.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Standing {
    /// Not known to have left: it takes part when its token is there.
    In,
    /// Its token went away at `since` (a step) and has not come back.
    Absent { since: u32 },
    /// Out for good since `step`.
    Departed { step: u32 },
    /// Discharged after `step`: takes part in nothing more.
    Discharged { step: u32 },
}

/// A log read back: its run, its steps in order, where every patient
/// stands, and whether it is finished.
#[derive(Clone, Debug, PartialEq)]
pub struct Journal {
    pub start: StartRecord,
    /// Step `t` is `steps[t]`.
    pub steps: Vec<StepRecord>,
    /// Every solve of the prices, in step order.
    pub solves: Vec<PricesRecord>,
    pub standing: Vec<Standing>,
    /// How many times the run was resumed.
    pub resumes: u32,
    pub finish: Option<FinishRecord>,
    /// A torn last line: its line number and byte count.
    pub torn: Option<(usize, u64)>,
    /// The bytes of the log up to its last complete record, newline
    /// included: where a resumed auctioneer truncates and appends.
    pub good_len: u64,
    /// Whether the last complete record lacks its newline.
    pub needs_newline: bool,
}

/// Why a log cannot be read back.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum JournalError {
    #[error("the log is empty")]
    Empty,
    #[error("line {line}: {message}")]
    Line { line: usize, message: String },
}

impl Journal {
    /// Reads a whole log.
    pub fn parse(text: &str) -> Result<Journal, JournalError> {
        let bad = |line: usize, message: String| JournalError::Line { line, message };
        let mut journal: Option<Journal> = None;
        let mut offset = 0u64;
        let mut pieces = text.split_inclusive('\n').peekable();
        let mut number = 0;
        while let Some(piece) = pieces.next() {
            number += 1;
            let last = pieces.peek().is_none();
            let terminated = piece.ends_with('\n');
            let line = piece.trim_end_matches('\n');
            let record = match serde_json::from_str::<Record>(line) {
                Ok(r) => r,
                // A crash mid-write leaves at most the last line torn.
                Err(_) if last && !terminated && journal.is_some() => {
                    if let Some(j) = &mut journal {
                        j.torn = Some((number, piece.len() as u64));
                    }
                    break;
                }
                Err(e) => {
                    let shown: String = line.chars().take(80).collect();
                    return Err(bad(number, format!("not a log record ({e}): {shown:?}")));
                }
            };
            offset += piece.len() as u64;
            let Some(j) = &mut journal else {
                let Record::Start(start) = record else {
                    return Err(bad(number, "the first record is not a start".to_string()));
                };
                let max = protocol::ward::MAX_WARD_SIZE;
                if let Some((field, v)) = [
                    ("patients", start.patients),
                    ("resources", start.resources),
                    ("horizon", start.horizon),
                    ("pathway_length", start.pathway_length),
                ]
                .into_iter()
                .find(|(_, v)| *v > max)
                .or_else(|| {
                    Some(("run_steps", start.steps()))
                        .filter(|(_, v)| *v > protocol::ward::MAX_RUN_STEPS)
                }) {
                    return Err(bad(
                        number,
                        format!("the start has {field} {v}, more than this build's limit of {max}"),
                    ));
                }
                if (!start.copies.is_empty() && start.copies.len() != start.resources as usize)
                    || start.copies.contains(&0)
                {
                    return Err(bad(
                        number,
                        format!(
                            "the start has copies {:?}: one of at least 1 per resource ({} resources)",
                            start.copies, start.resources
                        ),
                    ));
                }
                if start.format != JOURNAL_FORMAT {
                    return Err(bad(
                        number,
                        format!(
                            "log format {}, this build reads format {JOURNAL_FORMAT}",
                            start.format
                        ),
                    ));
                }
                journal = Some(Journal {
                    standing: vec![Standing::In; start.patients as usize],
                    start,
                    steps: Vec::new(),
                    solves: Vec::new(),
                    resumes: 0,
                    finish: None,
                    torn: None,
                    good_len: offset,
                    needs_newline: !terminated,
                });
                continue;
            };
            j.good_len = offset;
            j.needs_newline = !terminated;
            j.apply(record).map_err(|m| bad(number, m))?;
        }
        journal.ok_or(JournalError::Empty)
    }

    fn apply(&mut self, record: Record) -> Result<(), String> {
        if self.finish.is_some() {
            return Err("a record after the finish".to_string());
        }
        let n = self.start.patients;
        let patient_ok = |p: PatientId| {
            if p < n {
                Ok(p as usize)
            } else {
                Err(format!("patient {p}, but the run has {n} patients"))
            }
        };
        let next = self.steps.len() as u32;
        match record {
            Record::Start(_) => {
                return Err("a second start: one log holds one run".to_string());
            }
            Record::Resume { step, .. } => {
                if step != next {
                    return Err(format!(
                        "a resume at step {step}, but the log holds steps 0..{next}"
                    ));
                }
                self.resumes += 1;
            }
            Record::Allocation(s) => {
                if s.step != next {
                    return Err(if s.step < next {
                        format!("step {} logged twice", s.step)
                    } else {
                        format!("step {} logged, but step {next} is missing", s.step)
                    });
                }
                if s.step >= self.start.steps() {
                    return Err(format!(
                        "step {}, past the run's {} steps",
                        s.step,
                        self.start.steps()
                    ));
                }
                let market = &s.market.resources;
                if !market.is_empty() && market.len() != self.start.resources as usize {
                    return Err(format!(
                        "step {}: market statistics of {} resources, but the run has {}",
                        s.step,
                        market.len(),
                        self.start.resources
                    ));
                }
                // Every step of one auctioneer build has its statistics or
                // none does (a log written before they existed): totals
                // rebuilt from some steps only would be wrong.
                if let Some(first) = self.steps.first() {
                    if first.market.resources.is_empty() != market.is_empty() {
                        return Err(format!(
                            "step {} {} market statistics, but step 0 {}: a log written by two builds",
                            s.step,
                            if market.is_empty() { "has no" } else { "has" },
                            if market.is_empty() { "has" } else { "has none" }
                        ));
                    }
                }
                if let Some(r) = market.iter().position(|m| m.grants > m.bids) {
                    return Err(format!(
                        "step {}: the market statistics grant resource {r} more often than it was bid on",
                        s.step
                    ));
                }
                let (mut patients, mut resources) = (BTreeSet::new(), BTreeMap::new());
                for &[p, r] in &s.grants {
                    patient_ok(p)?;
                    if r >= self.start.resources {
                        return Err(format!(
                            "resource {r}, but the run has {} resources",
                            self.start.resources
                        ));
                    }
                    let uses = resources.entry(r).or_insert(0u32);
                    *uses += 1;
                    let copies = self.start.copies_of(r);
                    if !patients.insert(p) || (*uses > copies && copies == 1) {
                        return Err(format!(
                            "step {}: patient {p} or resource {r} granted twice",
                            s.step
                        ));
                    }
                    if *uses > copies {
                        return Err(format!(
                            "step {}: resource {r} granted {uses} times, but it has {copies} copies",
                            s.step
                        ));
                    }
                }
                for &p in &s.active {
                    patient_ok(p)?;
                }
                self.steps.push(s);
            }
            Record::Prices(r) => {
                if r.step != next || self.solves.last().is_some_and(|l| l.step >= r.step) {
                    return Err(format!(
                        "prices solved at step {}, but the step under way is {next}{}",
                        r.step,
                        if self.solves.last().is_some_and(|l| l.step == r.step) {
                            " and its prices are logged"
                        } else {
                            ""
                        }
                    ));
                }
                let m = self.start.resources;
                let cells = self.start.steps().saturating_sub(r.step) as usize * m as usize;
                if !r.prices.is_valid()
                    || r.prices.from != r.step
                    || r.prices.m != m
                    || r.prices.prices.len() != cells
                {
                    return Err(format!(
                        "prices of step {}: {} values over {} resources from step {}, but the run's window from there is {cells} finite values, none negative, over {m} resources",
                        r.step,
                        r.prices.prices.len(),
                        r.prices.m,
                        r.prices.from
                    ));
                }
                for &[p, round] in &r.missing {
                    patient_ok(p)?;
                    if round >= r.rounds {
                        return Err(format!(
                            "prices of step {}: patient {p} missing in round {round} of {}",
                            r.step, r.rounds
                        ));
                    }
                }
                self.solves.push(r);
            }
            Record::Absent { patient, step, .. } => {
                let p = patient_ok(patient)?;
                if self.standing[p] == Standing::In {
                    self.standing[p] = Standing::Absent { since: step };
                }
            }
            Record::Back { patient, .. } => {
                let p = patient_ok(patient)?;
                if matches!(self.standing[p], Standing::Absent { .. }) {
                    self.standing[p] = Standing::In;
                }
            }
            Record::Departed { patient, step } => {
                let p = patient_ok(patient)?;
                if !matches!(self.standing[p], Standing::Discharged { .. }) {
                    self.standing[p] = Standing::Departed { step };
                }
            }
            Record::Discharged { patient, step } => {
                let p = patient_ok(patient)?;
                // Out for good stays out for good.
                if !matches!(self.standing[p], Standing::Departed { .. }) {
                    self.standing[p] = Standing::Discharged { step };
                }
            }
            Record::NoReport { patient, .. } => {
                patient_ok(patient)?;
            }
            Record::Finish(f) => {
                if f.steps != next {
                    return Err(format!(
                        "a finish after {} steps, but the log holds {next}",
                        f.steps
                    ));
                }
                self.finish = Some(f);
            }
        }
        Ok(())
    }

    /// The last solve of the prices logged, if any.
    pub fn last_solve(&self) -> Option<&PricesRecord> {
        self.solves.last()
    }

    /// The number of steps logged.
    pub fn logged(&self) -> u32 {
        self.steps.len() as u32
    }

    /// Every grant, as `(step, grant)`, in step then patient order.
    pub fn allocations(&self) -> Vec<(u32, Grant)> {
        self.steps
            .iter()
            .flat_map(|s| s.grants().map(move |g| (s.step, g)))
            .collect()
    }

    /// The steps in which `patient` was granted a resource.
    pub fn granted_steps(&self, patient: PatientId) -> impl Iterator<Item = u32> + '_ {
        self.steps
            .iter()
            .filter(move |s| s.grants.iter().any(|g| g[0] == patient))
            .map(|s| s.step)
    }

    /// Patients out for good, with the step.
    pub fn departed(&self) -> Vec<(PatientId, u32)> {
        self.standing
            .iter()
            .enumerate()
            .filter_map(|(p, s)| match *s {
                Standing::Departed { step } => Some((p as PatientId, step)),
                _ => None,
            })
            .collect()
    }

    /// Each step's time from its opening to its allocation.
    pub fn step_micros(&self) -> Vec<u64> {
        self.steps.iter().map(|s| s.micros).collect()
    }

    /// Checks that the log is of the run `start` describes, naming the
    /// first field that differs.
    pub fn check_run(&self, start: &StartRecord) -> Result<(), String> {
        let mine = &self.start;
        let fields: [(&str, String, String); 9] = [
            ("run", mine.run.clone(), start.run.clone()),
            ("ward", mine.ward.clone(), start.ward.clone()),
            ("mechanism", mine.mechanism.clone(), start.mechanism.clone()),
            (
                "patients",
                mine.patients.to_string(),
                start.patients.to_string(),
            ),
            (
                "resources",
                mine.resources.to_string(),
                start.resources.to_string(),
            ),
            (
                "horizon",
                mine.horizon.to_string(),
                start.horizon.to_string(),
            ),
            (
                "pathway_length",
                mine.pathway_length.to_string(),
                start.pathway_length.to_string(),
            ),
            (
                "run_steps",
                mine.steps().to_string(),
                start.steps().to_string(),
            ),
            (
                "copies",
                format!("{:?}", mine.copies),
                format!("{:?}", start.copies),
            ),
        ];
        match fields.into_iter().find(|(_, a, b)| a != b) {
            None => Ok(()),
            Some((field, logged, given)) => Err(format!(
                "the log is of another run: its start has {field} {logged}, this auctioneer's ward has {field} {given}; one log holds one run"
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn start() -> StartRecord {
        StartRecord {
            format: JOURNAL_FORMAT,
            run: "r".to_string(),
            mechanism: "fcfs".to_string(),
            patients: 3,
            resources: 2,
            horizon: 10,
            pathway_length: 2,
            run_steps: None,
            copies: Vec::new(),
            ward: "sha256:00".to_string(),
        }
    }

    fn step(t: u32, grants: Vec<[u32; 2]>) -> Record {
        Record::Allocation(StepRecord {
            step: t,
            rounds: 1,
            grants,
            active: vec![0, 1, 2],
            ..StepRecord::default()
        })
    }

    /// `record` (an allocation) with market statistics of `resources`
    /// resources, `grants` on resource 0 and no bids.
    fn with_market(record: Record, resources: usize, grants: u32) -> Record {
        let Record::Allocation(mut s) = record else {
            return record;
        };
        s.market.resources = vec![protocol::market::ResourceMarket::default(); resources];
        s.market.resources[0].grants = grants;
        Record::Allocation(s)
    }

    fn text(records: &[Record]) -> String {
        records.iter().map(|r| r.to_line() + "\n").collect()
    }

    #[test]
    fn a_log_reads_back_with_its_steps_and_standings() {
        let records = vec![
            Record::Start(start()),
            step(0, vec![[0, 1], [2, 0]]),
            Record::Absent {
                patient: 1,
                step: 1,
                round: 0,
            },
            step(1, vec![]),
            Record::Discharged {
                patient: 2,
                step: 1,
            },
            Record::Resume {
                step: 2,
                torn: Some(12),
            },
            Record::Departed {
                patient: 1,
                step: 2,
            },
            step(2, vec![[0, 0]]),
            Record::Finish(FinishRecord {
                steps: 3,
                complete: true,
                ..FinishRecord::default()
            }),
        ];
        let j = Journal::parse(&text(&records)).expect("reads");
        assert_eq!(j.logged(), 3);
        assert_eq!(j.resumes, 1);
        assert_eq!(
            j.standing,
            vec![
                Standing::In,
                Standing::Departed { step: 2 },
                Standing::Discharged { step: 1 }
            ]
        );
        assert_eq!(j.granted_steps(0).collect::<Vec<_>>(), vec![0, 2]);
        assert_eq!(j.allocations().len(), 3);
        assert!(j.finish.as_ref().is_some_and(|f| f.complete));
        assert_eq!(j.torn, None);
        assert_eq!(j.good_len, text(&records).len() as u64);
    }

    /// Out for good stays out for good: a discharge logged after a
    /// departure does not bring the patient back as discharged.
    #[test]
    fn a_solve_of_the_prices_reads_back_and_a_bad_one_is_named() {
        let solve = |step: u32, prices: Vec<f64>, missing: Vec<[u32; 2]>| {
            Record::Prices(PricesRecord {
                step,
                rounds: 3,
                prices: Prices {
                    from: step,
                    m: 2,
                    prices,
                },
                missing,
            })
        };
        // Step 0 prices the 10 steps of the run, step 1 the 9 after it.
        let good = [
            Record::Start(start()),
            solve(0, vec![0.5; 20], vec![[2, 1]]),
            step(0, vec![]),
            solve(1, vec![1.0 / 3.0; 18], vec![]),
        ];
        let j = Journal::parse(&text(&good)).expect("parses");
        assert_eq!(j.solves.len(), 2);
        assert_eq!(j.solves[0].missing, vec![[2, 1]]);
        let last = j.last_solve().expect("a solve");
        assert_eq!((last.step, last.prices.prices[0]), (1, 1.0 / 3.0));
        let bad = |record: Record, word: &str| {
            let records = [Record::Start(start()), step(0, vec![]), record];
            let e = Journal::parse(&text(&records)).expect_err(word).to_string();
            assert!(e.starts_with("line 3:") && e.contains(word), "{e}");
        };
        bad(solve(0, vec![0.5; 20], vec![]), "step under way is 1");
        bad(solve(1, vec![0.5; 20], vec![]), "18 finite values");
        bad(solve(1, vec![-1.0; 18], vec![]), "none negative");
        bad(solve(1, vec![0.5; 18], vec![[3, 0]]), "patient 3");
        bad(solve(1, vec![0.5; 18], vec![[0, 3]]), "round 3 of 3");
        let twice = [
            Record::Start(start()),
            solve(0, vec![0.5; 20], vec![]),
            solve(0, vec![0.5; 20], vec![]),
        ];
        let e = Journal::parse(&text(&twice))
            .expect_err("twice")
            .to_string();
        assert!(e.contains("its prices are logged"), "{e}");
    }

    #[test]
    fn a_departure_is_not_undone_by_a_later_discharge() {
        let records = [
            Record::Start(start()),
            step(0, vec![]),
            Record::Departed {
                patient: 1,
                step: 1,
            },
            Record::Discharged {
                patient: 1,
                step: 0,
            },
            Record::Discharged {
                patient: 2,
                step: 0,
            },
        ];
        let j = Journal::parse(&text(&records)).expect("a valid log");
        assert_eq!(j.standing[1], Standing::Departed { step: 1 });
        assert_eq!(j.standing[2], Standing::Discharged { step: 0 });
    }

    #[test]
    fn a_torn_last_line_is_dropped_and_nothing_else() {
        let good = text(&[Record::Start(start()), step(0, vec![[0, 1]])]);
        let torn = format!("{good}{{\"event\":\"allocation\",\"step\":1,\"gra");
        let j = Journal::parse(&torn).expect("a torn last line is dropped");
        assert_eq!(j.logged(), 1);
        assert_eq!(j.torn, Some((3, 35)));
        assert_eq!(j.good_len, good.len() as u64);
        // A whole last record without its newline is kept.
        let unterminated = good.trim_end().to_string();
        let j = Journal::parse(&unterminated).expect("reads");
        assert_eq!((j.logged(), j.torn, j.needs_newline), (1, None, true));
        // Anything else that is not a record is an error naming its line.
        let cases: Vec<(String, &str)> = vec![
            (String::new(), "the log is empty"),
            (
                {
                    let mut big = start();
                    big.patients = 4_000_000_000;
                    text(&[Record::Start(big)])
                },
                "line 1: the start has patients 4000000000, more than this build's limit",
            ),
            (format!("{good}garbage\n"), "line 3: not a log record"),
            (format!("garbage\n{good}"), "line 1: not a log record"),
            (
                text(&[step(0, vec![])]),
                "line 1: the first record is not a start",
            ),
            (
                text(&[Record::Start(start()), step(0, vec![]), step(0, vec![])]),
                "line 3: step 0 logged twice",
            ),
            (
                text(&[Record::Start(start()), step(1, vec![])]),
                "line 2: step 1 logged, but step 0 is missing",
            ),
            (
                text(&[Record::Start(start()), Record::Start(start())]),
                "line 2: a second start: one log holds one run",
            ),
            (
                text(&[Record::Start(start()), step(0, vec![[3, 0]])]),
                "line 2: patient 3, but the run has 3 patients",
            ),
            (
                text(&[Record::Start(start()), step(0, vec![[0, 0], [1, 0]])]),
                "granted twice",
            ),
            (
                text(&[
                    Record::Start(start()),
                    Record::Finish(FinishRecord::default()),
                    step(0, vec![]),
                ]),
                "line 3: a record after the finish",
            ),
            (
                text(&[Record::Start(start()), with_market(step(0, vec![]), 3, 0)]),
                "line 2: step 0: market statistics of 3 resources, but the run has 2",
            ),
            (
                text(&[Record::Start(start()), with_market(step(0, vec![]), 2, 1)]),
                "line 2: step 0: the market statistics grant resource 0 more often than it was bid on",
            ),
            (
                text(&[
                    Record::Start(start()),
                    with_market(step(0, vec![]), 2, 0),
                    step(1, vec![]),
                ]),
                "line 3: step 1 has no market statistics, but step 0 has",
            ),
        ];
        for (log, expected) in cases {
            let err = Journal::parse(&log).expect_err(expected).to_string();
            assert!(err.contains(expected), "{expected}: {err}");
        }
    }

    #[test]
    fn a_log_of_another_run_is_named() {
        let j = Journal::parse(&text(&[Record::Start(start())])).expect("reads");
        assert_eq!(j.check_run(&start()), Ok(()));
        let mut other = start();
        other.ward = "sha256:01".to_string();
        let err = j.check_run(&other).expect_err("another ward");
        assert!(
            err.contains("ward sha256:00, this auctioneer's ward has ward sha256:01"),
            "{err}"
        );
    }
}

//! The one reader of the auctioneer's write-ahead log (JSON lines), over
//! `auctioneer::journal`'s record types.
//!
//! Two ways to read it, for two needs:
//!
//! - [`LogTail`], while the run goes on: each look reads only the bytes
//!   appended since the last and parses each complete line as a
//!   [`Record`], keeping the counts the processes watching the run decide
//!   on (`scenario launch` and `scenario soak` starting later patients,
//!   the soak's nemesis and its recoveries, `scenario wait-step`). A line
//!   is a record by its parsed `event`, never by its bytes, so the order
//!   of a record's fields does not matter.
//! - [`parse_log`], once the run is over (or for a snapshot of it): the
//!   whole log through [`Journal::parse`], the validating parser a
//!   restarted auctioneer and `scenario replay` use.

use auctioneer::journal::{Journal, Record};
use protocol::{Grant, PatientId};
use std::collections::BTreeSet;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// What the log has said so far, read as it grows.
#[derive(Debug)]
pub struct LogTail {
    path: PathBuf,
    /// The bytes read up to the end of the last complete line.
    offset: u64,
    allocations: u32,
    taken_part: u32,
    discharged: BTreeSet<PatientId>,
    finished: bool,
}

impl LogTail {
    /// A tail of the log at `path`, which need not exist yet (the
    /// auctioneer creates it when it starts).
    pub fn new(path: &Path) -> LogTail {
        LogTail {
            path: path.to_path_buf(),
            offset: 0,
            allocations: 0,
            taken_part: 0,
            discharged: BTreeSet::new(),
            finished: false,
        }
    }

    /// Reads the complete lines appended since the last call. A torn last
    /// line (the auctioneer mid-write, or killed mid-write) is left for a
    /// later look, when it is whole or gone. A log that shrank below what
    /// was read (not expected: a resumed auctioneer only drops a torn line,
    /// never read) is read again from its start. A line that is not a
    /// record says nothing here: [`parse_log`] is the judge of a log's
    /// validity. A log not there (yet) leaves everything as it was.
    pub fn refresh(&mut self) -> &mut LogTail {
        let Ok(mut file) = std::fs::File::open(&self.path) else {
            return self;
        };
        let len = file.metadata().map(|m| m.len()).unwrap_or(0);
        if len < self.offset {
            *self = LogTail::new(&self.path);
        }
        if len == self.offset || file.seek(SeekFrom::Start(self.offset)).is_err() {
            return self;
        }
        let mut bytes = Vec::new();
        if file.read_to_end(&mut bytes).is_err() {
            return self;
        }
        let Some(end) = bytes.iter().rposition(|&b| b == b'\n') else {
            return self;
        };
        for line in bytes[..end].split(|&b| b == b'\n') {
            match serde_json::from_slice::<Record>(line) {
                Ok(Record::Allocation(s)) => {
                    self.allocations += 1;
                    if s.active
                        .iter()
                        .any(|p| !s.withdrawn.iter().any(|w| w[0] == *p))
                    {
                        self.taken_part += 1;
                    }
                }
                Ok(Record::Discharged { patient, .. }) => {
                    self.discharged.insert(patient);
                }
                Ok(Record::Finish(_)) => self.finished = true,
                _ => {}
            }
        }
        self.offset += end as u64 + 1;
        self
    }

    /// The steps logged (allocation records).
    pub fn allocations(&self) -> u32 {
        self.allocations
    }

    /// The allocation records in which some patient took part (an `active`
    /// patient not `withdrawn`): a step closed with every patient withdrawn
    /// (its router away for longer than a round deadline) moved nothing.
    pub fn taken_part(&self) -> u32 {
        self.taken_part
    }

    /// The patients a report said are discharged.
    pub fn discharged(&self) -> &BTreeSet<PatientId> {
        &self.discharged
    }

    /// The log holds its finish record.
    pub fn finished(&self) -> bool {
        self.finished
    }
}

/// What the auctioneer's log says.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ParsedLog {
    pub allocations: Vec<(u32, Grant)>,
    pub step_micros: Vec<u64>,
    /// Patients out for good, with the step.
    pub departed: Vec<(PatientId, u32)>,
    pub steps: u32,
    pub finished: bool,
    /// The finish record says the run could not complete, and why.
    pub cut_short: Option<String>,
    /// How many times the auctioneer resumed the run.
    pub resumes: u32,
    /// A log that cannot be read back ([`Journal::parse`]'s error).
    pub error: Option<String>,
}

/// Reads the auctioneer's write-ahead log with the parser a restarted
/// auctioneer and `scenario replay` use.
pub fn parse_log(text: &str) -> ParsedLog {
    match Journal::parse(text) {
        Err(e) => ParsedLog {
            error: Some(e.to_string()),
            ..ParsedLog::default()
        },
        Ok(j) => ParsedLog {
            allocations: j.allocations(),
            step_micros: j.step_micros(),
            departed: j.departed(),
            steps: j.finish.as_ref().map_or(j.logged(), |f| f.steps),
            finished: j.finish.is_some(),
            cut_short: j
                .finish
                .as_ref()
                .filter(|f| !f.complete)
                .map(|f| f.reason.clone().unwrap_or_default()),
            resumes: j.resumes,
            error: None,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use auctioneer::journal::{FinishRecord, StartRecord, StepRecord};
    use std::io::Write;

    fn step(t: u32, active: Vec<PatientId>, withdrawn: Vec<[u32; 3]>) -> String {
        Record::Allocation(StepRecord {
            step: t,
            active,
            withdrawn,
            ..StepRecord::default()
        })
        .to_line()
    }

    fn finish() -> String {
        Record::Finish(FinishRecord::default()).to_line()
    }

    fn append(path: &Path, text: &str) {
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .expect("open the log");
        file.write_all(text.as_bytes()).expect("append");
    }

    /// The same record with its fields in reverse order of the
    /// auctioneer's (`event` last instead of first).
    fn reordered(line: &str) -> String {
        let value: serde_json::Value = serde_json::from_str(line).expect("a record");
        let object = value.as_object().expect("an object");
        let mut fields: Vec<String> = object
            .iter()
            .filter(|(k, _)| *k != "event")
            .rev()
            .map(|(k, v)| format!("{}:{v}", serde_json::Value::from(k.as_str())))
            .collect();
        fields.push(format!("\"event\":{}", object["event"]));
        let text = format!("{{{}}}", fields.join(","));
        assert!(!text.starts_with("{\"event\""), "{text}");
        text
    }

    #[test]
    fn the_tail_reads_a_log_written_in_pieces() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("log.jsonl");
        let mut tail = LogTail::new(&path);
        // No log yet: nothing, and no error.
        assert_eq!(tail.refresh().allocations(), 0);
        assert!(!tail.finished());

        // A torn last line is not read until it is whole.
        let one = step(1, vec![0, 1], vec![]);
        let discharged = Record::Discharged {
            patient: 3,
            step: 0,
        }
        .to_line();
        append(
            &path,
            &format!("{}\n{discharged}\n{}", step(0, vec![0], vec![]), &one[..10]),
        );
        tail.refresh();
        assert_eq!(tail.allocations(), 1);
        assert_eq!(tail.taken_part(), 1);
        assert!(tail.discharged().contains(&3));
        append(&path, &one[10..]);
        tail.refresh();
        assert_eq!(tail.allocations(), 1, "still no newline");
        append(&path, "\n");
        tail.refresh();
        assert_eq!(tail.allocations(), 2);

        // Lines appended between looks: only they are read, once each.
        // Patient 0 withdrawn, the only one active: the step moved nothing.
        append(&path, &format!("{}\n", step(2, vec![0], vec![[0, 0, 0]])));
        tail.refresh();
        tail.refresh();
        assert_eq!(tail.allocations(), 3);
        assert_eq!(tail.taken_part(), 2);
        // A line that is no record says nothing.
        append(&path, "not a record\n\n");
        assert_eq!(tail.refresh().allocations(), 3);
        append(&path, &format!("{}\n", finish()));
        assert!(tail.refresh().finished());
    }

    #[test]
    fn the_tail_reads_a_log_that_shrank_from_its_start() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("log.jsonl");
        let mut tail = LogTail::new(&path);
        let lines: String = (0..3).map(|t| step(t, vec![0], vec![]) + "\n").collect();
        std::fs::write(&path, format!("{lines}{}\n", finish())).expect("write");
        tail.refresh();
        assert_eq!(tail.allocations(), 3);
        assert!(tail.finished());
        std::fs::write(&path, format!("{}\n", step(0, vec![], vec![]))).expect("write");
        tail.refresh();
        assert_eq!(tail.allocations(), 1);
        assert_eq!(tail.taken_part(), 0);
        assert!(!tail.finished());
    }

    #[test]
    fn the_tail_reads_records_whatever_their_field_order() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("log.jsonl");
        let discharged = Record::Discharged {
            patient: 2,
            step: 1,
        }
        .to_line();
        let text = [step(0, vec![1], vec![]), discharged, finish()]
            .iter()
            .map(|l| reordered(l) + "\n")
            .collect::<String>();
        std::fs::write(&path, text).expect("write");
        let mut tail = LogTail::new(&path);
        tail.refresh();
        assert_eq!(tail.allocations(), 1);
        assert_eq!(tail.taken_part(), 1);
        assert!(tail.discharged().contains(&2));
        assert!(tail.finished());
    }

    #[test]
    fn the_whole_log_gives_allocations_departures_and_steps() {
        let start = StartRecord {
            format: auctioneer::journal::JOURNAL_FORMAT,
            run: "r".to_string(),
            mechanism: "fcfs".to_string(),
            patients: 3,
            resources: 4,
            horizon: 10,
            pathway_length: 4,
            ward: "sha256:00".to_string(),
            run_steps: None,
            copies: Vec::new(),
        };
        let step = |t: u32, grants: Vec<[u32; 2]>, micros| {
            Record::Allocation(StepRecord {
                step: t,
                grants,
                micros,
                ..StepRecord::default()
            })
        };
        let records = [
            Record::Start(start),
            step(0, vec![[0, 3], [2, 1]], 120),
            Record::Absent {
                patient: 2,
                step: 1,
                round: 0,
            },
            Record::Departed {
                patient: 2,
                step: 1,
            },
            step(1, vec![], 80),
            Record::Finish(FinishRecord {
                steps: 2,
                complete: false,
                reason: Some("why".to_string()),
                ..FinishRecord::default()
            }),
        ];
        let text: String = records.iter().map(|r| r.to_line() + "\n").collect();
        let parsed = parse_log(&text);
        let g = |patient, resource| Grant { patient, resource };
        assert_eq!(parsed.allocations, vec![(0, g(0, 3)), (0, g(2, 1))]);
        assert_eq!(parsed.step_micros, vec![120, 80]);
        assert_eq!(parsed.departed, vec![(2, 1)]);
        assert_eq!(parsed.steps, 2);
        assert!(parsed.finished);
        assert_eq!(parsed.cut_short.as_deref(), Some("why"));
        let bad = parse_log("not json\n");
        assert!(bad.error.is_some_and(|e| e.contains("line 1")));
        // The whole-log parse does not care for field order either.
        let reordered: String = records
            .iter()
            .map(|r| reordered(&r.to_line()) + "\n")
            .collect();
        assert_eq!(parse_log(&reordered), parsed);
    }
}

//! The auctioneer's write-ahead log on disk: one [`Record`] per line
//! (`crate::journal`). A step's allocation is written and synced
//! (`File::sync_data`) before it is published, so that whatever an agent
//! has heard is in the log; the other records are flushed as they come and
//! reach the disk with the next sync.
//!
//! One log holds one run. Opening a log that already holds records reads it
//! back ([`Journal::parse`]): a log of another run, or of a finished run,
//! is refused; a torn last line (a crash mid-write) is cut off and
//! reported; the run then resumes from the first step the log does not
//! hold.

use super::error::AuctioneerError;
use crate::journal::{Journal, Record, StartRecord};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

/// The write-ahead log (or nothing, without `--log`).
pub(super) struct Log {
    path: PathBuf,
    out: Option<BufWriter<File>>,
}

impl Log {
    /// Opens (or creates) the log of the run `start` describes. Returns the
    /// journal of an earlier life of this run, to resume from.
    pub(super) fn open(
        path: Option<PathBuf>,
        start: &StartRecord,
    ) -> Result<(Log, Option<Journal>), AuctioneerError> {
        let Some(path) = path else {
            return Ok((
                Log {
                    path: PathBuf::new(),
                    out: None,
                },
                None,
            ));
        };
        let fail = |message: String| AuctioneerError::Log {
            path: path.clone(),
            message,
        };
        let refuse = |message: String| AuctioneerError::LogRefused {
            path: path.clone(),
            message,
        };
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .read(true)
            .append(true)
            .open(&path)
            .map_err(|e| fail(e.to_string()))?;
        // One writer: a second auctioneer on the same log (the first one
        // frozen, not dead) would decide steps the first one decides too.
        lock(&file).map_err(&refuse)?;
        let text = {
            use std::io::Read;
            let mut bytes = Vec::new();
            file.read_to_end(&mut bytes)
                .map_err(|e| fail(e.to_string()))?;
            String::from_utf8(bytes).map_err(|e| {
                refuse(format!(
                    "byte {} is not UTF-8: not a log of this system",
                    e.utf8_error().valid_up_to()
                ))
            })?
        };
        let mut log = Log {
            path: path.clone(),
            out: None,
        };
        if text.is_empty() || is_torn_start(&text) {
            if !text.is_empty() {
                tracing::warn!(
                    "{}: dropping a torn start line ({} bytes): a crash in the middle of the first write",
                    path.display(),
                    text.len()
                );
                file.set_len(0)
                    .map_err(|e| fail(format!("cutting off the torn start line: {e}")))?;
            }
            log.out = Some(BufWriter::new(file));
            log.write(&Record::Start(start.clone()), true)?;
            return Ok((log, None));
        }
        let journal = check(&text, start).map_err(refuse)?;
        if let Some((line, bytes)) = journal.torn {
            tracing::warn!(
                "{}: dropping a torn last line (line {line}, {bytes} bytes): a crash in the middle of a write",
                path.display()
            );
            file.set_len(journal.good_len)
                .map_err(|e| fail(format!("cutting off the torn last line: {e}")))?;
        }
        log.out = Some(BufWriter::new(file));
        if journal.needs_newline {
            log.raw(b"\n")?;
        }
        log.write(
            &Record::Resume {
                step: journal.logged(),
                torn: journal.torn.map(|(_, bytes)| bytes),
            },
            true,
        )?;
        Ok((log, Some(journal)))
    }

    fn raw(&mut self, bytes: &[u8]) -> Result<(), AuctioneerError> {
        if let Some(out) = &mut self.out {
            out.write_all(bytes).map_err(|e| AuctioneerError::Log {
                path: self.path.clone(),
                message: e.to_string(),
            })?;
        }
        Ok(())
    }

    /// Appends `record`; with `sync`, flushes it and syncs the file's data
    /// to disk before returning.
    pub(super) fn write(&mut self, record: &Record, sync: bool) -> Result<(), AuctioneerError> {
        let mut line = record.to_line();
        line.push('\n');
        self.raw(line.as_bytes())?;
        if let Some(out) = &mut self.out {
            let synced = out.flush().and_then(|()| {
                if sync {
                    out.get_ref().sync_data()
                } else {
                    Ok(())
                }
            });
            synced.map_err(|e| AuctioneerError::Log {
                path: self.path.clone(),
                message: e.to_string(),
            })?;
        }
        Ok(())
    }
}

/// Whether `text`, a log's whole content, can be resumed by the run
/// `start` describes: a log of this run, not finished.
pub(super) fn check(text: &str, start: &StartRecord) -> Result<Journal, String> {
    let journal = Journal::parse(text).map_err(|e| e.to_string())?;
    journal.check_run(start)?;
    if let Some(f) = &journal.finish {
        return Err(format!(
            "the run {} finished after {} steps; one log holds one run: give a new file for a new run",
            start.run, f.steps
        ));
    }
    Ok(journal)
}

/// A log that is one unterminated line that is not a record: the start
/// record torn by a crash in the middle of the very first write.
pub(super) fn is_torn_start(text: &str) -> bool {
    !text.contains('\n') && serde_json::from_str::<Record>(text).is_err()
}

/// Takes the log's exclusive lock, or says who holds it.
pub(super) fn lock(file: &File) -> Result<(), String> {
    match file.try_lock() {
        Ok(()) => Ok(()),
        Err(std::fs::TryLockError::WouldBlock) => Err(
            "another process holds this log (an auctioneer of this run still running, perhaps frozen or cut off): stop it first; one log has one writer".to_string(),
        ),
        Err(std::fs::TryLockError::Error(e)) => Err(format!("locking the log: {e}")),
    }
}

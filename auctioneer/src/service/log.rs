//! The auctioneer's JSON-lines log: one line per event (`start`,
//! `allocation`, `silent`, `no-report`, `left`, `finish`), flushed after
//! every step. `scenario launch` reads the allocations back from it.

use super::AuctioneerError;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

/// The JSON-lines log: one line per event, flushed after every step.
pub(super) struct Log {
    path: PathBuf,
    out: Option<BufWriter<File>>,
}

impl Log {
    pub(super) fn open(path: Option<PathBuf>) -> Result<Log, AuctioneerError> {
        let Some(path) = path else {
            return Ok(Log {
                path: PathBuf::new(),
                out: None,
            });
        };
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| AuctioneerError::Log {
                path: path.clone(),
                message: e.to_string(),
            })?;
        Ok(Log {
            path,
            out: Some(BufWriter::new(file)),
        })
    }

    pub(super) fn line(&mut self, value: serde_json::Value) -> Result<(), AuctioneerError> {
        if let Some(out) = &mut self.out {
            serde_json::to_writer(&mut *out, &value)
                .map_err(std::io::Error::from)
                .and_then(|()| out.write_all(b"\n"))
                .map_err(|e| AuctioneerError::Log {
                    path: self.path.clone(),
                    message: e.to_string(),
                })?;
        }
        Ok(())
    }

    pub(super) fn flush(&mut self) -> Result<(), AuctioneerError> {
        if let Some(out) = &mut self.out {
            out.flush().map_err(|e| AuctioneerError::Log {
                path: self.path.clone(),
                message: e.to_string(),
            })?;
        }
        Ok(())
    }
}

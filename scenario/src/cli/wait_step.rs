//! `scenario wait-step LOG STEPS`: the arrival gate of the compose
//! deployment (the `arrival-<a>` services of the override `scenario
//! deploy` writes). It exits once the auctioneer's log holds STEPS steps
//! (allocation records), the moment `scenario launch` starts the process of
//! a patient arriving at step STEPS + 1, so that a later patient's
//! container starts, and registers, in the middle of the run, as a patient
//! walking in would. A run that ends (its finish record) before that step
//! never needs the patient: the gate fails, saying so, rather than hold
//! `docker compose up` forever.

use anyhow::{bail, Result};
use scenario::live::log::LogTail;
use std::path::PathBuf;
use std::time::Duration;

/// How often the log is read again: a gate only needs to open within a
/// step or so, and reads nothing but what was appended.
const POLL: Duration = Duration::from_millis(200);

/// The command's flags.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The auctioneer's log (`auctioneer --log FILE`), read as it grows; a
    /// log not there yet (the auctioneer not started) is waited for.
    pub log: PathBuf,
    /// The steps the log must hold before the gate opens.
    pub steps: u32,
}

pub fn run(args: Args) -> Result<()> {
    let mut tail = LogTail::new(&args.log);
    loop {
        tail.refresh();
        let logged = tail.allocations();
        if logged >= args.steps {
            println!("the log holds {logged} steps (waited for {})", args.steps);
            return Ok(());
        }
        if tail.finished() {
            bail!(
                "the run finished after {logged} steps, before step {}: this patient never arrives",
                args.steps
            );
        }
        std::thread::sleep(POLL);
    }
}

#[cfg(test)]
mod tests {
    use auctioneer::journal::{FinishRecord, Record, StepRecord};
    use std::io::Write;
    use std::path::{Path, PathBuf};
    use std::process::{Child, Command, Output, Stdio};
    use std::time::{Duration, Instant};

    /// The real `scenario` binary, beside this test executable's folder
    /// (`target/debug/deps/..`), where `cargo build --workspace --bins`
    /// puts it.
    fn scenario_bin() -> PathBuf {
        let exe = std::env::current_exe().expect("current exe");
        let dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target directory");
        let path = dir.join(format!("scenario{}", std::env::consts::EXE_SUFFIX));
        assert!(
            path.exists(),
            "{} is missing: run `cargo build --workspace --bins` before the tests",
            path.display()
        );
        path
    }

    fn wait_step(log: &Path, steps: u32) -> Child {
        Command::new(scenario_bin())
            .arg("wait-step")
            .arg(log)
            .arg(steps.to_string())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("scenario wait-step starts")
    }

    fn append(path: &Path, text: &str) {
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .and_then(|mut f| f.write_all(text.as_bytes()))
            .expect("append to the log");
    }

    fn step(t: u32) -> String {
        Record::Allocation(StepRecord {
            step: t,
            ..StepRecord::default()
        })
        .to_line()
            + "\n"
    }

    /// Whether the gate is still waiting, some polls after the last append.
    fn waiting(child: &mut Child) -> bool {
        std::thread::sleep(Duration::from_millis(700));
        child.try_wait().expect("try_wait").is_none()
    }

    fn finish(child: Child) -> Output {
        let deadline = Instant::now() + Duration::from_secs(30);
        let mut child = child;
        while child.try_wait().expect("try_wait").is_none() {
            if Instant::now() > deadline {
                let _ = child.kill();
                panic!("scenario wait-step did not exit");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        child.wait_with_output().expect("output")
    }

    #[test]
    fn wait_step_opens_once_the_log_holds_the_steps() {
        let dir = tempfile::tempdir().expect("temp dir");
        let log = dir.path().join("allocations.jsonl");
        let mut gate = wait_step(&log, 2);
        // No log yet: it waits for one.
        assert!(waiting(&mut gate));
        append(&log, &step(0));
        assert!(waiting(&mut gate));
        // A torn second step is no step yet.
        let second = step(1);
        append(&log, &second[..12]);
        assert!(waiting(&mut gate));
        append(&log, &second[12..]);
        let out = finish(gate);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{:?}: {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(stdout, "the log holds 2 steps (waited for 2)\n");
    }

    #[test]
    fn wait_step_fails_when_the_run_finishes_first() {
        let dir = tempfile::tempdir().expect("temp dir");
        let log = dir.path().join("allocations.jsonl");
        append(&log, &step(0));
        let mut gate = wait_step(&log, 3);
        assert!(waiting(&mut gate));
        append(
            &log,
            &format!(
                "{}{}\n",
                step(1),
                Record::Finish(FinishRecord::default()).to_line()
            ),
        );
        let out = finish(gate);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains(
                "the run finished after 2 steps, before step 3: this patient never arrives"
            ),
            "{stderr}"
        );
        assert!(out.stdout.is_empty());
    }
}

//! The one supervisor of the child processes a networked run starts
//! (`scenario launch`, `scenario soak`).
//!
//! A [`Proc`] is one program with its arguments. Each start of it is a
//! life: the first, or a restart after the last life ended, with the same
//! program and arguments (a killed router comes back on the same endpoint,
//! an auctioneer with the same ward and log, an agent with the same card).
//! The supervisor polls a life for its exit, samples its resident memory
//! for a peak, kills it (SIGKILL) or terminates it (SIGTERM, then SIGKILL
//! after a patience), says how it failed, and kills whatever still runs
//! when the `Proc` is dropped, so that a run given up on (an error, a
//! timeout, a panic) leaves no process behind.

use std::ffi::{OsStr, OsString};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// How often [`Proc::terminate`] looks whether the process has exited.
const TERMINATE_POLL: Duration = Duration::from_millis(20);

/// The `VmRSS` of a process, in KiB.
pub fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The path of the workspace binary `name` in `dir`, or an error saying how
/// to build it.
pub fn binary(dir: &Path, name: &str) -> anyhow::Result<PathBuf> {
    let path = dir.join(name);
    if path.is_file() {
        Ok(path)
    } else {
        anyhow::bail!(
            "cannot find the {name} binary at {}: build it with `cargo build --workspace --bins`",
            path.display()
        )
    }
}

/// One start of the process.
#[derive(Debug)]
struct Life {
    child: Child,
    started: Instant,
    peak_kib: u64,
    status: Option<ExitStatus>,
    /// Killed by [`Proc::kill`]: its end says nothing of the process, only
    /// that its supervisor stopped it.
    killed: bool,
    /// Where its stderr went, when not to this process's own.
    stderr: Option<PathBuf>,
}

/// One supervised program: its lives, the last one the current.
#[derive(Debug)]
pub struct Proc {
    name: String,
    program: PathBuf,
    args: Vec<OsString>,
    stderr_dir: Option<PathBuf>,
    lives: Vec<Life>,
}

impl Proc {
    /// A program not started yet; `name` ("agent 3") names it in messages.
    pub fn new(name: impl Into<String>, program: &Path) -> Proc {
        Proc {
            name: name.into(),
            program: program.to_path_buf(),
            args: Vec::new(),
            stderr_dir: None,
            lives: Vec::new(),
        }
    }

    pub fn arg(&mut self, arg: impl AsRef<OsStr>) -> &mut Proc {
        self.args.push(arg.as_ref().to_os_string());
        self
    }

    pub fn args<I, S>(&mut self, args: I) -> &mut Proc
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        self.args
            .extend(args.into_iter().map(|a| a.as_ref().to_os_string()));
        self
    }

    /// Each life's stderr goes to a file of its own in `dir` (the name with
    /// `-` for spaces, the life's number, `.stderr`), kept for a failure's
    /// message and for inspection; without it, stderr is this process's.
    pub fn stderr_in(&mut self, dir: &Path) -> &mut Proc {
        self.stderr_dir = Some(dir.to_path_buf());
        self
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Starts a new life: the first, or a restart with the same program
    /// and arguments. Refused while the current life runs, which would
    /// leave it unsupervised.
    pub fn start(&mut self) -> anyhow::Result<()> {
        if self.running() {
            anyhow::bail!("{} is already running", self.name);
        }
        let mut command = Command::new(&self.program);
        command
            .args(&self.args)
            .stdin(Stdio::null())
            .stdout(Stdio::null());
        let stderr = match &self.stderr_dir {
            Some(dir) => {
                let path = dir.join(format!(
                    "{}.{}.stderr",
                    self.name.replace(' ', "-"),
                    self.lives.len()
                ));
                let file = std::fs::File::create(&path)
                    .map_err(|e| anyhow::anyhow!("creating {}: {e}", path.display()))?;
                command.stderr(file);
                Some(path)
            }
            None => None,
        };
        let child = command.spawn().map_err(|e| {
            anyhow::anyhow!("starting {} ({}): {e}", self.name, self.program.display())
        })?;
        self.lives.push(Life {
            child,
            started: Instant::now(),
            peak_kib: 0,
            status: None,
            killed: false,
            stderr,
        });
        Ok(())
    }

    /// How many times it was started.
    pub fn lives(&self) -> usize {
        self.lives.len()
    }

    /// Its current life runs (as last seen: [`Proc::poll`] looks again).
    pub fn running(&self) -> bool {
        self.lives.last().is_some_and(|l| l.status.is_none())
    }

    pub fn pid(&self) -> Option<u32> {
        self.lives
            .last()
            .filter(|l| l.status.is_none())
            .map(|l| l.child.id())
    }

    /// When its current (or last) life started.
    pub fn started_at(&self) -> Option<Instant> {
        self.lives.last().map(|l| l.started)
    }

    /// How its last life ended, once it has.
    pub fn status(&self) -> Option<ExitStatus> {
        self.lives.last().and_then(|l| l.status)
    }

    /// The largest resident set [`Proc::sample`] saw in its current (or
    /// last) life, in KiB; 0 before the first sample.
    pub fn peak_kib(&self) -> u64 {
        self.lives.last().map_or(0, |l| l.peak_kib)
    }

    /// Looks whether the current life has exited; how it ended, once it has.
    pub fn poll(&mut self) -> Option<ExitStatus> {
        let life = self.lives.last_mut()?;
        if life.status.is_none() {
            if let Ok(Some(status)) = life.child.try_wait() {
                life.status = Some(status);
            }
        }
        life.status
    }

    /// Samples the current life's resident set into its peak.
    pub fn sample(&mut self) {
        if let Some(life) = self.lives.last_mut().filter(|l| l.status.is_none()) {
            if let Some(kib) = rss_kib(life.child.id()) {
                life.peak_kib = life.peak_kib.max(kib);
            }
        }
    }

    /// SIGKILL, and wait for it. The life counts as killed by its
    /// supervisor: a failure, since it did not finish.
    pub fn kill(&mut self) {
        self.stop(true);
    }

    fn stop(&mut self, killed: bool) {
        if let Some(life) = self.lives.last_mut().filter(|l| l.status.is_none()) {
            let _ = life.child.kill();
            life.status = life.child.wait().ok();
            life.killed = killed;
        }
    }

    /// SIGTERM, then SIGKILL if it has not exited within `patience`;
    /// whether it exited in time. One that did not says so by its status
    /// (killed by SIGKILL), not as stopped by its supervisor.
    pub fn terminate(&mut self, patience: Duration) -> bool {
        let Some(pid) = self.pid() else {
            return true;
        };
        let _ = Command::new("kill")
            .args(["-TERM", &pid.to_string()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
        let until = Instant::now() + patience;
        while self.poll().is_none() && Instant::now() < until {
            std::thread::sleep(TERMINATE_POLL);
        }
        let in_time = !self.running();
        self.stop(false);
        in_time
    }

    /// Why its last life is not a success (exit status 0), on one line:
    /// the name, which restarted copy, how it ended and, when its stderr
    /// went to a file, the last lines it wrote there. `None` for a success
    /// and for a program never started.
    pub fn failure(&self) -> Option<String> {
        let life = self.lives.last()?;
        let why = match life.status {
            Some(s) if s.success() && !life.killed => return None,
            _ if life.killed => "did not finish (killed when the run was given up)".to_string(),
            Some(s) => format!("failed: {s}"),
            None => "did not finish".to_string(),
        };
        let restarted = if self.lives.len() > 1 {
            format!(" (restarted copy {})", self.lives.len() - 1)
        } else {
            String::new()
        };
        let stderr = life
            .stderr
            .as_ref()
            .map(|file| format!("; its stderr ends: {}", stderr_tail(file)))
            .unwrap_or_default();
        Some(format!("{}{restarted} {why}{stderr}", self.name))
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.stop(false);
    }
}

/// The last few lines a process wrote on stderr, on one line.
fn stderr_tail(file: &Path) -> String {
    let text = std::fs::read_to_string(file).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let tail = &lines[lines.len().saturating_sub(3)..];
    if tail.is_empty() {
        "(nothing)".to_string()
    } else {
        tail.join(" | ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sleep(seconds: &str) -> Proc {
        let mut p = Proc::new("the sleeper", Path::new("sleep"));
        p.arg(seconds);
        p
    }

    /// Whether the process `pid` still exists (a zombie counts as gone).
    fn exists(pid: u32) -> bool {
        std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
            !s.rsplit(')')
                .next()
                .unwrap_or("")
                .trim_start()
                .starts_with('Z')
        })
    }

    #[test]
    fn a_live_process_is_polled_sampled_and_killed() {
        let mut p = sleep("30");
        assert_eq!(p.failure(), None, "never started");
        assert_eq!(p.poll(), None);
        p.start().expect("sleep starts");
        assert!(p.start().is_err(), "a second start while it runs");
        let pid = p.pid().expect("running");
        assert_eq!(p.poll(), None);
        assert!(p.running());
        p.sample();
        assert!(p.peak_kib() > 0, "sleep has a resident set");
        p.kill();
        assert!(!p.running());
        assert!(!exists(pid));
        assert!(p.status().is_some_and(|s| !s.success()));
        let failure = p.failure().expect("a killed process did not finish");
        assert!(
            failure.starts_with("the sleeper did not finish"),
            "{failure}"
        );
    }

    #[test]
    fn an_exit_is_seen_and_a_failure_says_how_it_ended() {
        let mut ok = sleep("0");
        ok.start().expect("sleep starts");
        let until = Instant::now() + Duration::from_secs(10);
        while ok.poll().is_none() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(ok.status().is_some_and(|s| s.success()));
        assert_eq!(ok.failure(), None);

        let dir = tempfile::tempdir().expect("temp dir");
        let mut bad = Proc::new("agent 7", Path::new("sh"));
        bad.args(["-c", "echo one >&2; echo two >&2; exit 3"])
            .stderr_in(dir.path());
        bad.start().expect("sh starts");
        while bad.poll().is_none() {
            std::thread::sleep(Duration::from_millis(10));
        }
        assert_eq!(
            bad.failure().as_deref(),
            Some("agent 7 failed: exit status: 3; its stderr ends: one | two")
        );
        assert!(dir.path().join("agent-7.0.stderr").is_file());
    }

    #[test]
    fn a_restart_is_a_new_life_with_the_same_arguments() {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut p = Proc::new("the router", Path::new("sh"));
        p.args(["-c", "echo started >&2; exec sleep 30"])
            .stderr_in(dir.path());
        p.start().expect("starts");
        let first = p.pid().expect("running");
        p.kill();
        p.start().expect("starts again");
        let second = p.pid().expect("running again");
        assert_ne!(first, second);
        assert_eq!(p.lives(), 2);
        p.kill();
        p.start().expect("and again");
        assert_eq!(p.lives(), 3);
        assert!(p.running());
        // Still running is not finished either.
        assert!(p
            .failure()
            .is_some_and(|f| f.starts_with("the router (restarted copy 2) did not finish;")));
        let until = Instant::now() + Duration::from_secs(10);
        while std::fs::read_to_string(dir.path().join("the-router.2.stderr"))
            .unwrap_or_default()
            .is_empty()
            && Instant::now() < until
        {
            std::thread::sleep(Duration::from_millis(10));
        }
        p.kill();
        let failure = p.failure().expect("killed");
        assert!(
            failure.starts_with("the router (restarted copy 2) did not finish"),
            "{failure}"
        );
        assert!(failure.ends_with("its stderr ends: started"), "{failure}");
        for life in 0..3 {
            assert!(dir
                .path()
                .join(format!("the-router.{life}.stderr"))
                .is_file());
        }
    }

    #[test]
    fn terminate_waits_for_a_sigterm_then_kills() {
        // `sleep` dies of SIGTERM at once.
        let mut p = sleep("30");
        p.start().expect("starts");
        assert!(p.terminate(Duration::from_secs(10)));
        assert!(!p.running());
        assert!(p
            .failure()
            .is_some_and(|f| f.contains("failed: signal: 15")));
        // A process that ignores SIGTERM is killed after the patience.
        let dir = tempfile::tempdir().expect("temp dir");
        let mut stubborn = Proc::new("the stubborn", Path::new("sh"));
        stubborn
            .args([
                "-c",
                "trap '' TERM; echo trapped >&2; while :; do sleep 0.05; done",
            ])
            .stderr_in(dir.path());
        stubborn.start().expect("starts");
        // A SIGTERM before the trap is set would end it at once.
        let said = dir.path().join("the-stubborn.0.stderr");
        let until = Instant::now() + Duration::from_secs(10);
        while !std::fs::read_to_string(&said).is_ok_and(|t| t.contains("trapped")) {
            assert!(Instant::now() < until, "the shell never set its trap");
            std::thread::sleep(Duration::from_millis(10));
        }
        let pid = stubborn.pid().expect("running");
        let started = Instant::now();
        assert!(!stubborn.terminate(Duration::from_millis(300)));
        assert!(started.elapsed() >= Duration::from_millis(300));
        assert!(!stubborn.running());
        assert!(!exists(pid));
        assert!(stubborn
            .failure()
            .is_some_and(|f| f.contains("failed: signal: 9")));
        // Nothing to terminate: in time.
        assert!(sleep("1").terminate(Duration::ZERO));
    }

    #[test]
    fn a_dropped_proc_kills_what_still_runs() {
        let mut p = sleep("30");
        p.start().expect("starts");
        let pid = p.pid().expect("running");
        assert!(exists(pid));
        drop(p);
        assert!(!exists(pid));
    }
}

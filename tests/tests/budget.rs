//! Work that cannot fit is refused before it starts,
//! with one line naming the fields and the estimate, and the estimate is
//! the memory a run really takes. The limit is the real one: an
//! address-space rlimit or a cgroup's memory limit counts, and is named.

use crate::support::{bin, root, scenario_file, stderr};
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn scenario_text(patients: u32, horizon: &str) -> String {
    format!(
        "name = \"budget\"\npatients = {patients}\nresources = 4\nconditions = 4\npathway_length = 4\nhorizon = {horizon}\ndraws = 1\ntrials = 1\nmechanisms = [\"regret-iterative\"]\nseed = 1\n"
    )
}

/// "needs about 534.8 MiB" in bytes.
fn estimate(err: &str) -> f64 {
    let rest = err.split("needs about ").nth(1).expect("an estimate");
    let mut words = rest.split_whitespace();
    let v: f64 = words.next().and_then(|v| v.parse().ok()).expect("a number");
    let unit = match words.next() {
        Some("KiB") => 1024.0,
        Some("MiB") => 1024.0 * 1024.0,
        Some("GiB") => 1024.0 * 1024.0 * 1024.0,
        other => panic!("unit {other:?}"),
    };
    v * unit
}

#[test]
fn a_run_that_cannot_fit_is_refused_at_once_naming_the_fields() {
    let dir = tempfile::tempdir().expect("temp dir");
    // About 50 GiB of policy values on a 24 GiB machine (3000 patients
    // needed 58 GB when the policies kept their
    // regret and Q tables; with V alone it needs 18 GiB, which may fit);
    // and a million patients, which used to sit silent.
    for (patients, word) in [(5000, "GiB"), (1_000_000, "PiB")] {
        let file = scenario_file(&dir, "big.toml", &scenario_text(patients, "\"10N\""));
        for args in [
            vec!["run", file.to_str().expect("utf-8")],
            vec![
                "simulate",
                file.to_str().expect("utf-8"),
                "--patients",
                &patients.to_string(),
                "--mechanism",
                "fcfs",
                "--draw",
                "0",
                "--trial",
                "0",
            ],
        ] {
            let started = Instant::now();
            let out = Command::new(bin("scenario"))
                .args(&args)
                .env_remove("AUCMDP_MEMORY_LIMIT")
                .output()
                .expect("runs");
            let err = stderr(&out);
            assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
            assert!(
                started.elapsed() < Duration::from_secs(60),
                "refused before any work"
            );
            for needed in [
                format!("fields `patients` = {patients}"),
                "`horizon` = 10N".to_string(),
                format!("{word} of memory"),
                "AUCMDP_MEMORY_LIMIT".to_string(),
            ] {
                assert!(err.contains(&needed), "{needed}: {err}");
            }
            assert_eq!(err.lines().count(), 1, "{err}");
        }
    }
    // A bad override is named.
    let file = scenario_file(&dir, "small.toml", &scenario_text(4, "40"));
    let out = Command::new(bin("scenario"))
        .args(["run", file.to_str().expect("utf-8")])
        .env("AUCMDP_MEMORY_LIMIT", "lots")
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("AUCMDP_MEMORY_LIMIT: \"lots\""),
        "{}",
        stderr(&out)
    );
}

/// The estimate against the measured peak (`VmHWM`, polled) of a trial that
/// fits: 40 patients over 20000 steps, about 200 MiB of policies.
#[test]
fn the_estimate_is_the_measured_peak() {
    let dir = tempfile::tempdir().expect("temp dir");
    let file = scenario_file(&dir, "mid.toml", &scenario_text(40, "20000"));
    let file = file.to_str().expect("utf-8");
    let args = [
        "simulate",
        file,
        "--patients",
        "40",
        "--mechanism",
        "regret-iterative",
        "--draw",
        "0",
        "--trial",
        "0",
        "--json",
    ];
    // The estimate, as the refusal under a tiny limit states it.
    let refused = Command::new(bin("scenario"))
        .args(args)
        .env("AUCMDP_MEMORY_LIMIT", "1K")
        .output()
        .expect("runs");
    assert_eq!(refused.status.code(), Some(2));
    let estimated = estimate(&stderr(&refused));
    let mut child = Command::new(bin("scenario"))
        .args(args)
        .env_remove("AUCMDP_MEMORY_LIMIT")
        .stdout(Stdio::null())
        .spawn()
        .expect("runs");
    let mut peak_kib = 0u64;
    let status = loop {
        if let Ok(status) = std::fs::read_to_string(format!("/proc/{}/status", child.id())) {
            if let Some(kib) = status
                .lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|k| k.parse::<u64>().ok())
            {
                peak_kib = peak_kib.max(kib);
            }
        }
        if let Some(status) = child.try_wait().expect("try_wait") {
            break status;
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    assert!(status.success());
    let measured = (peak_kib * 1024) as f64;
    let ratio = measured / estimated;
    assert!(
        (0.75..=1.25).contains(&ratio),
        "measured peak {measured} B against the estimate {estimated} B: {ratio:.3}"
    );
}

#[test]
fn an_agent_and_the_auctioneer_refuse_what_cannot_fit() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = Command::new(bin("scenario"))
        .arg("deploy")
        .arg(root().join("scenarios/demo.toml"))
        .args([
            "--patients",
            "4",
            "--mechanism",
            "fcfs",
            "--draw",
            "0",
            "--trial",
            "0",
        ])
        .arg("--out")
        .arg(dir.path())
        .output()
        .expect("deploy runs");
    assert!(out.status.success(), "{}", stderr(&out));
    let card = dir.path().join("patient-0.json");
    let out = Command::new(bin("agent"))
        .arg("--card")
        .arg(&card)
        .args(["--insecure", "--connect", "tcp/127.0.0.1:1"])
        .env("AUCMDP_MEMORY_LIMIT", "1K")
        .output()
        .expect("runs");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("field `ward.horizon` = 40") && err.contains("needs about"),
        "{err}"
    );
    let out = Command::new(bin("auctioneer"))
        .arg("--ward")
        .arg(dir.path().join("ward.json"))
        .args(["--insecure", "--listen", "tcp/127.0.0.1:1"])
        .env("AUCMDP_MEMORY_LIMIT", "1")
        .output()
        .expect("runs");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("fields `horizon` = 40") && err.contains("AUCMDP_MEMORY_LIMIT"),
        "{err}"
    );
    // A launch counts one agent process per patient.
    let out = Command::new(bin("scenario"))
        .arg("launch")
        .arg(root().join("scenarios/demo.toml"))
        .args([
            "--patients",
            "10",
            "--mechanism",
            "fcfs",
            "--draw",
            "0",
            "--trial",
            "0",
        ])
        .env("AUCMDP_MEMORY_LIMIT", "100M")
        .output()
        .expect("runs");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("10 agent processes"), "{err}");
}

/// The limit this machine gives a process (MemAvailable, rlimits, cgroups).
fn machine_limit() -> u64 {
    net::MemoryLimit::from_files(None, &|path| std::fs::read_to_string(path).ok())
        .expect("this machine's limits read")
        .bytes
}

/// `scenario run` and `simulate` of 3000 patients over 10N
/// steps (about 18 GiB of policies), each through `sh -c 'PREFIX && exec
/// scenario ARGS'`.
fn refused_3000(dir: &tempfile::TempDir, prefix: &str) -> Vec<Output> {
    let file = scenario_file(dir, "big.toml", &scenario_text(3000, "\"10N\""));
    let file = file.to_str().expect("utf-8");
    [
        vec!["run", file],
        vec![
            "simulate",
            file,
            "--patients",
            "3000",
            "--mechanism",
            "fcfs",
            "--draw",
            "0",
            "--trial",
            "0",
        ],
    ]
    .into_iter()
    .map(|run| {
        Command::new("sh")
            .arg("-c")
            .arg(format!("{prefix} && exec \"$0\" \"$@\""))
            .arg(bin("scenario"))
            .args(run)
            .env_remove("AUCMDP_MEMORY_LIMIT")
            .output()
            .expect("sh runs")
    })
    .collect()
}

/// Under `ulimit -v` (what a batch scheduler or a container sets) the
/// 3000-patient run fits the machine's MemAvailable but not the address
/// space: it is refused at once naming RLIMIT_AS, where it used to abort
/// mid-solve with `memory allocation of ... failed` (exit 134).
#[test]
fn an_address_space_limit_is_counted_and_named() {
    let dir = tempfile::tempdir().expect("temp dir");
    // 4000000 KiB (what a batch scheduler might set), or less where the machine leaves less, so
    // that the rlimit is the limit that binds.
    let kib = 4_000_000u64.min(machine_limit() / 1024 / 2);
    for out in refused_3000(&dir, &format!("ulimit -v {kib}")) {
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "refused, not aborted: {err}");
        for needed in [
            "fields `patients` = 3000".to_string(),
            "GiB of memory".to_string(),
            format!(
                "of the process's address-space limit (RLIMIT_AS: {} less the ",
                net::human(kib * 1024)
            ),
            "AUCMDP_MEMORY_LIMIT".to_string(),
        ] {
            assert!(err.contains(&needed), "{needed}: {err}");
        }
        assert_eq!(err.lines().count(), 1, "{err}");
    }
}

/// A child cgroup with a memory limit, made under this process's own (or,
/// in v2, under the hierarchy's root where the own cgroup cannot have a
/// child with the memory controller), removed when dropped.
struct LimitedCgroup {
    dir: PathBuf,
    limit_file: &'static str,
}

impl LimitedCgroup {
    fn new(bytes: u64) -> Result<LimitedCgroup, String> {
        let read = |path: &str| std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"));
        let cgroups = net::memory_cgroups(
            &read("/proc/self/cgroup")?,
            read("/proc/self/mountinfo").ok().as_deref(),
        )
        .map_err(|e| e.to_string())?;
        let mut why = Vec::new();
        for cgroup in cgroups {
            let (limit_file, parents) = match cgroup.version {
                net::CgroupVersion::V2 => ("memory.max", vec![cgroup.dir, cgroup.mount]),
                net::CgroupVersion::V1 => ("memory.limit_in_bytes", vec![cgroup.dir]),
            };
            for parent in parents {
                let dir = parent.join(format!("aucmdp-budget-{}", std::process::id()));
                if let Err(e) = std::fs::create_dir(&dir) {
                    why.push(format!("{}: {e}", dir.display()));
                    continue;
                }
                let made = LimitedCgroup { dir, limit_file };
                match std::fs::write(made.dir.join(limit_file), bytes.to_string()) {
                    Ok(()) => return Ok(made),
                    Err(e) => why.push(format!("{}: {e}", made.dir.join(limit_file).display())),
                }
            }
        }
        Err(format!(
            "no memory cgroup could be made: {}",
            if why.is_empty() {
                "this process is in no memory cgroup hierarchy".to_string()
            } else {
                why.join("; ")
            }
        ))
    }
}

impl Drop for LimitedCgroup {
    fn drop(&mut self) {
        // Its processes have exited; the kernel may take a moment to see it.
        for _ in 0..50 {
            if std::fs::remove_dir(&self.dir).is_ok() || !self.dir.exists() {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        eprintln!("budget: could not remove the cgroup {}", self.dir.display());
    }
}

/// In a cgroup whose memory limit is 1 GiB the 3000-patient run is
/// refused at once, naming the cgroup's limit file.
#[test]
#[ignore = "needs root and a writable memory cgroup (v2 memory.max or v1 memory.limit_in_bytes); run it with `-- --ignored`: where none can be made it fails, saying why"]
fn a_cgroup_memory_limit_is_counted_and_named() {
    let cgroup = LimitedCgroup::new(1 << 30).unwrap_or_else(|why| panic!("{why}"));
    let dir = tempfile::tempdir().expect("temp dir");
    let procs = cgroup.dir.join("cgroup.procs");
    let procs = procs.to_str().expect("utf-8");
    let limit_file = cgroup.dir.join(cgroup.limit_file);
    let outs = refused_3000(&dir, &format!("echo $$ > '{procs}'"));
    for out in outs {
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "refused, not aborted: {err}");
        for needed in [
            "fields `patients` = 3000".to_string(),
            format!(
                "of the cgroup's {} ({}: 1.0 GiB less the ",
                cgroup.limit_file,
                limit_file.display()
            ),
        ] {
            assert!(err.contains(&needed), "{needed}: {err}");
        }
        assert_eq!(err.lines().count(), 1, "{err}");
    }
}

//! `scenario soak`: a one-minute soak under the nemesis (fewer patients than
//! the shipped soak, to fit CI) passes every check, and kills and restarts
//! every kind of process at least once; so do shorter soaks of a ward
//! beyond the paper's and of priced beliefs.

use crate::support::{bin, root};
use std::process::Command;

/// `scenario soak ARGS --json`, which must exit 0: its document and its
/// stderr.
fn soak(args: &[&str]) -> (serde_json::Value, String) {
    let out = Command::new(bin("scenario"))
        .arg("soak")
        .args(args)
        .arg("--json")
        .current_dir(root())
        .output()
        .expect("scenario soak runs");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {stdout}\nstderr: {stderr}",
        out.status
    );
    let doc = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("stdout is not one JSON document ({e}): {stdout}"));
    (doc, stderr)
}

/// Half a minute of `file` at N = 10, a fault every 2 s with seed 1 (to
/// fit CI), with `extra` flags.
fn half_minute_soak(file: &str, extra: &[&str]) -> (serde_json::Value, String) {
    let mut args = vec![file, "--patients", "10", "--minutes", "0.5"];
    args.extend(["--fault-every-ms", "2000", "--seed", "1"]);
    args.extend_from_slice(extra);
    soak(&args)
}

#[test]
fn a_one_minute_soak_survives_every_kind_of_fault() {
    let (doc, stderr) = soak(&[
        "scenarios/soak.toml",
        "--patients",
        "10",
        "--minutes",
        "1",
        "--fault-every-ms",
        "2500",
        "--seed",
        "1",
    ]);
    assert_eq!(doc["failures"], serde_json::json!([]), "{doc}");
    assert!(doc["runs"].as_u64().is_some_and(|r| r >= 2), "{doc}");
    // Every downtime (at most 1 s) is shorter than the 5 s round deadline:
    // every run was checked against the simulator too.
    assert_eq!(doc["checked_against_simulate"], doc["runs"], "{doc}");
    assert!(doc["steps"].as_u64().is_some_and(|s| s > 0), "{doc}");
    assert!(doc["minutes"].as_f64().is_some_and(|m| m >= 1.0), "{doc}");
    for kind in ["agent", "auctioneer", "router"] {
        assert!(
            doc["faults"][kind].as_u64().is_some_and(|n| n >= 1),
            "no {kind} fault: {doc}"
        );
        let r = &doc["recovery_ms"][kind];
        let (p50, p99) = (r["p50"].as_u64(), r["p99"].as_u64());
        assert!(
            p50.is_some() && p99.is_some() && p50 <= p99,
            "{kind} recovery: {r}"
        );
        assert!(
            doc["memory"]["roles"][kind]["first_minute_kib"].is_number(),
            "{kind} memory: {doc}"
        );
    }
    // A one-minute soak is too short for the memory check, and says so.
    assert_eq!(doc["memory"]["checked"], false, "{doc}");
    // Each run is on stderr as it ends.
    assert!(stderr.contains("soak: run 1 "), "{stderr}");
}

/// `scenario soak` on a ward beyond the paper's (setup-j: Poisson arrivals,
/// copies, durations, partial orders, named conditions): every run checks
/// ok, the later patients' processes start mid-run and register (they take
/// part in logged steps), and the nemesis's faults happen. Half a minute,
/// to fit CI.
#[test]
fn a_soak_of_a_ward_beyond_the_papers_starts_later_patients_mid_run() {
    let (doc, stderr) = half_minute_soak("scenarios/setup-j.toml", &[]);
    assert_eq!(doc["failures"], serde_json::json!([]), "{doc}");
    assert_eq!(doc["scenario"], "setup-j", "{doc}");
    assert_eq!(doc["beliefs"], "paper", "{doc}");
    let runs = doc["run_list"].as_array().expect("run_list");
    assert!(!runs.is_empty(), "{doc}");
    for r in runs {
        assert_eq!(r["failures"], serde_json::json!([]), "{r}");
        assert!(r["steps"].as_u64().is_some_and(|s| s > 0), "{r}");
        // Every later patient registered mid-run and took part.
        assert_eq!(r["late_joined"], r["late_patients"], "{r}");
        // Every downtime is shorter than the round deadline: the run is
        // the simulator's too.
        assert_eq!(r["checked_against_simulate"], true, "{r}");
    }
    assert!(
        doc["late_joined"].as_u64().is_some_and(|n| n >= 1),
        "no later patient registered mid-run: {doc}"
    );
    let faults: u64 = ["agent", "auctioneer", "router"]
        .iter()
        .map(|k| doc["faults"][k].as_u64().unwrap_or(0))
        .sum();
    assert!(faults >= 1, "no fault: {doc}");
    for kind in ["agent", "auctioneer", "router"] {
        assert_eq!(
            doc["recovery_ms"][kind]["count"], doc["faults"][kind],
            "every {kind} fault recovered: {doc}"
        );
    }
    assert!(stderr.contains("soak: run 0 "), "{stderr}");
}

/// `scenario soak` under priced beliefs: a solve's rounds before every
/// step's bids, under the same nemesis. A router's restart brings every
/// patient back at once, during a solve's rounds as often as not: one
/// copy of the round goes out for all of them, each agent answers a round
/// once per registration, and every run is the simulator's. Half a
/// minute, to fit CI.
#[test]
fn a_priced_soak_survives_every_kind_of_fault() {
    let (doc, stderr) = half_minute_soak("scenarios/soak.toml", &["--beliefs", "priced"]);
    assert_eq!(doc["failures"], serde_json::json!([]), "{doc}");
    assert_eq!(doc["beliefs"], "priced", "{doc}");
    assert!(doc["runs"].as_u64().is_some_and(|r| r >= 1), "{doc}");
    assert_eq!(doc["checked_against_simulate"], doc["runs"], "{doc}");
    for kind in ["agent", "auctioneer", "router"] {
        assert!(
            doc["faults"][kind].as_u64().is_some_and(|n| n >= 1),
            "no {kind} fault: {doc}"
        );
        assert_eq!(
            doc["recovery_ms"][kind]["count"], doc["faults"][kind],
            "every {kind} fault recovered: {doc}"
        );
    }
    assert!(stderr.contains("soak: run 0 "), "{stderr}");
}

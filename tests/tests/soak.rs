//! `scenario soak`: a one-minute soak under the nemesis (fewer patients than
//! the shipped soak, to fit CI) passes every check, and kills and restarts
//! every kind of process at least once.

use crate::support::{bin, root};
use std::process::Command;

#[test]
fn a_one_minute_soak_survives_every_kind_of_fault() {
    let out = Command::new(bin("scenario"))
        .args(["soak", "scenarios/soak.toml", "--patients", "10"])
        .args(["--minutes", "1", "--fault-every-ms", "2500", "--seed", "1"])
        .arg("--json")
        .current_dir(root())
        .output()
        .expect("scenario soak runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {stdout}\nstderr: {stderr}",
        out.status
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("stdout is not one JSON document ({e}): {stdout}"));
    assert_eq!(doc["failures"], serde_json::json!([]), "{doc}");
    assert!(doc["runs"].as_u64().is_some_and(|r| r >= 2), "{doc}");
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

//! `scenario deploy` and the patient card: what each process is given, and
//! that a card gives its holder nothing of any other patient.

use crate::support::{bin, root, stderr, stdout};
use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::process::{Command, Output};

fn deploy(out: &Path, extra: &[&str]) -> Output {
    Command::new(bin("scenario"))
        .arg("deploy")
        .arg(root().join("scenarios/demo.toml"))
        .args(["--patients", "10", "--mechanism", "regret-iterative"])
        .args(["--draw", "0", "--trial", "1", "--run", "ward-7"])
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .expect("deploy runs")
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&read(path)).expect("json")
}

fn mode(path: &Path) -> u32 {
    std::fs::metadata(path)
        .expect("metadata")
        .permissions()
        .mode()
        & 0o777
}

/// The ward, one card per patient (mode 0600, in a
/// directory of mode 0700) and the compose override, and a line for each.
#[test]
fn deploy_writes_a_ward_a_private_card_per_patient_and_a_compose_override() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("ward");
    let out = deploy(&dir, &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    let said = stdout(&out);
    for word in [
        "ward.json",
        "10 patient cards, mode 0600",
        "compose.yml",
        "sha256:",
    ] {
        assert!(said.contains(word), "{word}: {said}");
    }
    // The demo's seed is small: deploy says what that costs.
    assert!(
        stderr(&out).contains("small enough to find by search"),
        "{}",
        stderr(&out)
    );
    assert_eq!(mode(&dir), 0o700);
    let ward = json(&dir.join("ward.json"));
    let keys: Vec<&str> = ward
        .as_object()
        .expect("object")
        .keys()
        .map(String::as_str)
        .collect();
    assert_eq!(
        keys,
        [
            "digest",
            "draw",
            "format",
            "horizon",
            "mechanism",
            "pathway_length",
            "patients",
            "resources",
            "run",
            "scenario",
            "trial",
            "version"
        ]
    );
    assert_eq!(ward["run"], "ward-7");
    assert_eq!(ward["scenario"], "demo");
    assert_eq!(
        (ward["draw"].as_u64(), ward["trial"].as_u64()),
        (Some(0), Some(1))
    );
    assert_eq!(ward["horizon"], 40);
    for p in 0..10 {
        let path = dir.join(format!("patient-{p}.json"));
        assert_eq!(mode(&path), 0o600, "{}", path.display());
        let card = json(&path);
        let keys: Vec<&str> = card
            .as_object()
            .expect("object")
            .keys()
            .map(String::as_str)
            .collect();
        assert_eq!(
            keys,
            [
                "format",
                "health_uniforms",
                "model",
                "patient",
                "rewards",
                "version",
                "ward"
            ]
        );
        assert_eq!(card["patient"], p);
        assert_eq!(card["ward"], ward);
        assert_eq!(card["health_uniforms"].as_array().map(Vec::len), Some(40));
    }
    // The credentials: 0600, and each process's configuration holds its
    // own password and no other.
    assert_eq!(mode(&dir.join("users.txt")), 0o600);
    let dictionary = String::from_utf8(read(&dir.join("users.txt"))).expect("utf-8");
    let users: Vec<(String, String)> = dictionary
        .lines()
        .map(|l| {
            let (u, p) = l.split_once(':').expect("user:password");
            (u.to_string(), p.to_string())
        })
        .collect();
    let mut names: Vec<&str> = users.iter().map(|(u, _)| u.as_str()).collect();
    names.sort_unstable();
    let mut expected: Vec<String> = (0..10).map(|p| format!("patient-{p}")).collect();
    expected.extend(["auctioneer".to_string(), "observer".to_string()]);
    expected.sort_unstable();
    assert_eq!(names, expected, "no collector without --collector");
    for (user, password) in &users {
        let path = dir.join("zenoh").join(format!("{user}.json5"));
        assert_eq!(mode(&path), 0o600, "{}", path.display());
        let text = String::from_utf8(read(&path)).expect("utf-8");
        assert!(text.contains(password.as_str()), "{user}'s own password");
        for (other, theirs) in &users {
            if other != user {
                assert!(
                    !text.contains(theirs.as_str()),
                    "{user}'s file holds {other}'s password"
                );
            }
        }
    }
    let router = json(&dir.join("router.json5"));
    assert_eq!(router["access_control"]["default_permission"], "deny");
    assert_eq!(router["listen"]["endpoints"][0], "tcp/127.0.0.1:7447");
    let compose = String::from_utf8(read(&dir.join("compose.yml"))).expect("utf-8");
    for p in 0..10 {
        assert!(compose.contains(&format!("  patient-{p}:")), "{compose}");
        assert_eq!(
            compose
                .matches(&format!("/patient-{p}.json:/card/patient.json:ro"))
                .count(),
            1
        );
    }
    // Deploying again over files with looser modes tightens them; a
    // smaller deployment with TLS leaves nothing of the larger one, and
    // its router key is private.
    let card0 = dir.join("patient-0.json");
    std::fs::set_permissions(&card0, std::fs::Permissions::from_mode(0o644)).expect("chmod");
    let again = deploy(&dir, &[]);
    assert!(again.status.success(), "{}", stderr(&again));
    assert_eq!(mode(&card0), 0o600);
    let smaller = Command::new(bin("scenario"))
        .arg("deploy")
        .arg(root().join("scenarios/demo.toml"))
        .args([
            "--patients",
            "3",
            "--mechanism",
            "fcfs",
            "--draw",
            "0",
            "--trial",
            "0",
        ])
        .args(["--run", "ward-8", "--tls", "--out"])
        .arg(&dir)
        .output()
        .expect("deploy runs");
    assert!(smaller.status.success(), "{}", stderr(&smaller));
    assert!(!dir.join("patient-3.json").exists() && !dir.join("zenoh/patient-9.json5").exists());
    assert!(dir.join("patient-2.json").exists());
    assert_eq!(mode(&dir.join("tls/router-key.pem")), 0o600);
    assert_eq!(mode(&dir.join("tls/ca.pem")), 0o644);
    assert!(stdout(&smaller).contains("its key was not kept"));
    assert!(!String::from_utf8(read(&dir.join("tls/ca.pem")))
        .expect("utf-8")
        .contains("PRIVATE KEY"));
}

/// `--tls --second-router 6`: patients 6 to 9 behind a second router.
/// It has its own configuration (mode 0600: it holds its password), a
/// dictionary of its patients alone (0600) and its own certificate and
/// key; the first router's dictionary has its user; the override puts
/// each patient on its router's network with that router's endpoint. A
/// deployment without it into the same directory removes its files.
#[test]
fn a_second_router_serves_the_later_patients_with_its_own_files() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("dep");
    let out = deploy(&dir, &["--tls", "--second-router", "6"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("patients 6..=9 connect to it"),
        "{}",
        stdout(&out)
    );
    assert_eq!(mode(&dir.join("router-b.json5")), 0o600);
    assert_eq!(mode(&dir.join("users-b.txt")), 0o600);
    assert_eq!(mode(&dir.join("tls/router-b-key.pem")), 0o600);
    assert_eq!(mode(&dir.join("tls/router-b.pem")), 0o644);
    let users_b = String::from_utf8(read(&dir.join("users-b.txt"))).expect("utf-8");
    let names: Vec<&str> = users_b
        .lines()
        .filter_map(|l| l.split(':').next())
        .collect();
    assert_eq!(names, ["patient-6", "patient-7", "patient-8", "patient-9"]);
    let users = String::from_utf8(read(&dir.join("users.txt"))).expect("utf-8");
    assert!(users.lines().any(|l| l.starts_with("router-b:")));
    assert!(
        !dir.join("zenoh/router-b.json5").exists(),
        "the second router's credentials are in its configuration only"
    );
    let config = json(&dir.join("router-b.json5"));
    let tls = &config["transport"]["link"]["tls"];
    assert_eq!(
        tls["listen_private_key"],
        dir.canonicalize()
            .expect("dir")
            .join("tls/router-b-key.pem")
            .display()
            .to_string()
    );
    let compose = String::from_utf8(read(&dir.join("compose.yml"))).expect("utf-8");
    let service = |name: &str| -> String {
        compose
            .split("\n\n  ")
            .find(|s| s.starts_with(&format!("{name}:\n")))
            .unwrap_or_else(|| panic!("no service {name}"))
            .to_string()
    };
    assert!(service("patient-5").contains("--connect=tls/router:7447"));
    assert!(service("patient-5").contains("- ward-a"));
    assert!(service("patient-6").contains("--connect=tls/router-b:7447"));
    assert!(service("patient-6").contains("- ward-b"));
    let second = service("router-b");
    assert!(second.contains("router-b.json5:/etc/zenoh/router.json5:ro"));
    assert!(!second.contains("router-key.pem") && !second.contains("users.txt"));

    let again = deploy(&dir, &["--tls"]);
    assert!(again.status.success(), "{}", stderr(&again));
    for gone in [
        "router-b.json5",
        "users-b.txt",
        "tls/router-b.pem",
        "tls/router-b-key.pem",
    ] {
        assert!(!dir.join(gone).exists(), "{gone} is stale");
    }
    let compose = String::from_utf8(read(&dir.join("compose.yml"))).expect("utf-8");
    assert!(!compose.contains("router-b") && !compose.contains("ward-a"));
}

/// An agent given card `p` cannot produce
/// any other patient's model or health draw from what it was given. Two
/// deployments that differ only in patient 3's model give every other
/// patient byte-identical cards, and a card holds nothing of another
/// patient: no seed, none of another patient's uniforms.
#[test]
fn a_card_reveals_nothing_of_any_other_patient() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let a = tmp.path().join("a");
    let b = tmp.path().join("b");
    let out = deploy(&a, &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    // Patient 3 gets another model: patient 5's, with another criticality.
    let mut model = json(&a.join("patient-5.json"))["model"].clone();
    model["criticality"] = serde_json::json!(0.25);
    let file = tmp.path().join("model-3.json");
    std::fs::write(&file, model.to_string()).expect("write");
    let spec = format!("3={}", file.display());
    let out = deploy(&b, &["--model", &spec]);
    assert!(out.status.success(), "{}", stderr(&out));
    for p in 0..10 {
        let name = format!("patient-{p}.json");
        let (ca, cb) = (read(&a.join(&name)), read(&b.join(&name)));
        if p == 3 {
            assert_ne!(ca, cb, "patient 3's card changed");
            assert_eq!(json(&b.join(&name))["model"], model);
        } else {
            assert_eq!(ca, cb, "patient {p}'s card is byte-identical");
        }
    }
    assert_eq!(read(&a.join("ward.json")), read(&b.join("ward.json")));
    let card0 = String::from_utf8(read(&a.join("patient-0.json"))).expect("utf-8");
    assert!(!card0.contains("seed"), "{card0}");
    assert!(
        !card0.contains("2026"),
        "the scenario's seed is not in the card"
    );
    for q in 1..10 {
        let other = json(&a.join(format!("patient-{q}.json")));
        for u in other["health_uniforms"].as_array().expect("array") {
            let u = u.to_string();
            assert!(
                !card0.contains(&u),
                "patient {q}'s uniform {u} is in patient 0's card"
            );
        }
    }
}

/// The agent is started from its card alone; the flags
/// that let it rebuild any patient are gone.
#[test]
fn the_agent_takes_a_card_and_no_scenario() {
    let help = Command::new(bin("agent"))
        .arg("--help")
        .output()
        .expect("runs");
    let text = stdout(&help);
    assert!(text.contains("--card <FILE>"), "{text}");
    for gone in [
        "--print-model",
        "--scenario",
        "--patient ",
        "--seed",
        "--draw",
    ] {
        assert!(!text.contains(gone), "{gone}: {text}");
    }
    let help = Command::new(bin("auctioneer"))
        .arg("--help")
        .output()
        .expect("runs");
    let text = stdout(&help);
    assert!(text.contains("--ward <FILE>"), "{text}");
    for gone in ["--scenario", "--seed", "--draw", "--mechanism"] {
        assert!(!text.contains(gone), "{gone}: {text}");
    }
}

/// Bad deploy flags fail before anything is written, naming the flag.
#[test]
fn bad_deploy_flags_are_named() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let demo = root().join("scenarios/demo.toml");
    let demo = demo.to_str().expect("utf-8");
    let out_dir = tmp.path().join("never");
    let out = out_dir.to_str().expect("utf-8");
    let base = |mechanism: &'static str, patients: &'static str, draw: &'static str| {
        vec![
            "deploy",
            demo,
            "--patients",
            patients,
            "--mechanism",
            mechanism,
            "--draw",
            draw,
            "--trial",
            "0",
            "--out",
            out,
        ]
    };
    let mut with_run = base("fcfs", "3", "0");
    with_run.extend(["--run", "a b"]);
    let mut with_model = base("fcfs", "3", "0");
    with_model.extend(["--model", "7=x.json"]);
    let with_flags = |flags: &[&'static str]| {
        let mut v = base("fcfs", "3", "0");
        v.extend_from_slice(flags);
        v
    };
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (base("uct", "3", "0"), "centralised planner"),
        (
            base("lottery", "3", "0"),
            "--mechanism: unknown mechanism \"lottery\"",
        ),
        (base("fcfs", "0", "0"), "--patients: expected at least 1"),
        (base("fcfs", "3", "99"), "--draw: 99 is out of range"),
        (with_run, "--run: run id \"a b\""),
        (
            with_model,
            "--model: patient \"7\" is not an index below --patients 3",
        ),
        (with_flags(&["--second-router", "1"]), "--tls"),
        (
            with_flags(&["--tls", "--second-router", "3"]),
            "--second-router: 3 is not a patient index below --patients 3",
        ),
        (
            with_flags(&[
                "--tls",
                "--second-router",
                "1",
                "--second-router-host",
                "router",
            ]),
            "--second-router-host: router is a name of the first router's certificate too",
        ),
        (
            with_flags(&["--tls", "--second-router-host", "b.example"]),
            "--second-router",
        ),
        (
            with_flags(&[
                "--tls",
                "--second-router",
                "1",
                "--second-router-host",
                "ROUTER.",
            ]),
            "--second-router-host: ROUTER. is a name of the first router's certificate too",
        ),
        (
            with_flags(&[
                "--tls",
                "--second-router",
                "1",
                "--second-router-host",
                "*.example",
            ]),
            "--second-router-host: *.example: a wildcard",
        ),
    ];
    for (args, word) in cases {
        let out = Command::new(bin("scenario"))
            .args(&args)
            .output()
            .expect("runs");
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(word), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(!out_dir.exists(), "nothing was written");
}

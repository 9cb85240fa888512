//! The networked system as real processes: `scenario launch`, `scenario
//! router`, `agent` and `auctioneer` on loopback TCP, multicast scouting
//! off, ports from the OS. Every wait has a generous timeout, and nothing
//! here measures speed (that is `netbench`'s job).

use crate::support::{bin, root};
use protocol::codec::{encode, HEADER_BYTES, MAX_MESSAGE_BYTES};
use protocol::keys::{Keys, RunId};
use protocol::wire::{
    Allocation, Announce, Answer, Ask, Finish, Message, Register, Report, Status,
};
use protocol::{Bid, BidKind, Health};
use scenario::launch::{free_port, parse_log, ParsedLog};
use scenario::net::{Mode, ZenohArgs};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::{Session, Wait};

const MECHANISMS: [&str; 5] = [
    "regret-iterative",
    "value-iterative",
    "regret-single",
    "fcfs",
    "sickest-first",
];

/// The longest any one process run may take here, on a loaded 2-core box.
const RUN_TIMEOUT: Duration = Duration::from_secs(300);

fn demo() -> PathBuf {
    root().join("scenarios/demo.toml")
}

fn demo_str() -> String {
    demo().display().to_string()
}

/// A process whose output is read on threads (so a chatty stderr cannot
/// block it) and which is killed if the test ends first.
struct Spawned {
    name: String,
    child: Option<Child>,
    stdout: Option<JoinHandle<Vec<u8>>>,
    stderr: Option<JoinHandle<Vec<u8>>>,
}

fn reader(mut pipe: impl Read + Send + 'static) -> JoinHandle<Vec<u8>> {
    std::thread::spawn(move || {
        let mut buf = Vec::new();
        let _ = pipe.read_to_end(&mut buf);
        buf
    })
}

impl Spawned {
    fn new(name: &str, command: &mut Command) -> Spawned {
        let mut child = command
            .current_dir(root())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        let stdout = child.stdout.take().map(reader);
        let stderr = child.stderr.take().map(reader);
        Spawned {
            name: name.to_string(),
            child: Some(child),
            stdout,
            stderr,
        }
    }

    /// Waits for the process to end, at most `timeout`.
    fn wait(mut self, timeout: Duration) -> Output {
        let mut child = self.child.take().expect("not yet waited");
        let deadline = Instant::now() + timeout;
        let status = loop {
            if let Some(status) = child.try_wait().expect("try_wait") {
                break status;
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                let err = self.stderr.take().map(|h| h.join().unwrap_or_default());
                panic!(
                    "{} did not finish within {timeout:?}; stderr: {}",
                    self.name,
                    String::from_utf8_lossy(&err.unwrap_or_default())
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let join = |h: Option<JoinHandle<Vec<u8>>>| h.map(|h| h.join().unwrap_or_default());
        Output {
            status,
            stdout: join(self.stdout.take()).unwrap_or_default(),
            stderr: join(self.stderr.take()).unwrap_or_default(),
        }
    }
}

impl Drop for Spawned {
    fn drop(&mut self) {
        if let Some(child) = &mut self.child {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A real zenoh router (`scenario router`) on a free loopback port.
struct Router {
    endpoint: String,
    _process: Spawned,
}

impl Router {
    fn start() -> Router {
        let port = free_port().expect("free port");
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let process = Spawned::new(
            "scenario router",
            Command::new(bin("scenario")).args(["router", "--listen", &endpoint]),
        );
        Router {
            endpoint,
            _process: process,
        }
    }
}

async fn client(endpoint: &str) -> Session {
    tokio::time::timeout(
        Duration::from_secs(60),
        scenario::net::open(&ZenohArgs::client(endpoint), Mode::Client),
    )
    .await
    .expect("connect within 60 s")
    .expect("open a zenoh session")
}

/// The auctioneer's status, if it answers within 2 s.
async fn status(session: &Session, keys: &Keys) -> Option<Status> {
    let replies = session
        .get(keys.status())
        .timeout(Duration::from_secs(2))
        .await
        .ok()?;
    let reply = tokio::time::timeout(Duration::from_secs(3), replies.recv_async())
        .await
        .ok()?
        .ok()?;
    let sample = reply.result().ok()?;
    serde_json::from_slice(&sample.payload().to_bytes()).ok()
}

/// Polls the status until `ready` holds, at most `timeout`.
async fn status_until(
    session: &Session,
    keys: &Keys,
    timeout: Duration,
    ready: impl Fn(&Status) -> bool,
) -> Status {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(s) = status(session, keys).await {
            if ready(&s) {
                return s;
            }
        }
        assert!(
            Instant::now() < deadline,
            "status not reached within {timeout:?}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn simulate(patients: u32, mechanism: &str, draw: u32, trial: u32) -> String {
    let out = Command::new(bin("scenario"))
        .args(["simulate", &demo_str(), "--json", "--mechanism", mechanism])
        .args(["--patients", &patients.to_string()])
        .args(["--draw", &draw.to_string(), "--trial", &trial.to_string()])
        .output()
        .expect("simulate runs");
    assert!(out.status.success(), "simulate: {}", text(&out.stderr));
    text(&out.stdout)
}

/// Waits for a spawned process off the async runtime (bounded by
/// `RUN_TIMEOUT`) and returns its output.
async fn wait(process: Spawned) -> Output {
    tokio::task::spawn_blocking(move || process.wait(RUN_TIMEOUT))
        .await
        .expect("join")
}

/// Waits for a spawned process and asserts that it succeeded.
async fn wait_ok(process: Spawned) -> Output {
    let out = wait(process).await;
    assert!(out.status.success(), "{}", text(&out.stderr));
    out
}

/// The allocations an auctioneer logged are exactly `scenario simulate`'s.
fn assert_log_matches_simulate(
    parsed: &ParsedLog,
    patients: u32,
    mechanism: &str,
    draw: u32,
    trial: u32,
) {
    let expected: serde_json::Value =
        serde_json::from_str(&simulate(patients, mechanism, draw, trial)).expect("json");
    let allocations: Vec<serde_json::Value> = parsed
        .allocations
        .iter()
        .map(|(t, g)| serde_json::json!([t, g.patient, g.resource]))
        .collect();
    assert_eq!(
        serde_json::Value::from(allocations),
        expected["allocations"]
    );
}

fn launch(patients: u32, mechanism: &str, draw: u32, trial: u32, extra: &[&str]) -> Spawned {
    Spawned::new(
        "scenario launch",
        Command::new(bin("scenario"))
            .args(["launch", &demo_str(), "--json", "--mechanism", mechanism])
            .args(["--patients", &patients.to_string()])
            .args(["--draw", &draw.to_string(), "--trial", &trial.to_string()])
            .args(extra),
    )
}

fn unique_run(tag: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("test-{tag}-{}-{nanos}", std::process::id())
}

fn keys(run: &str) -> Keys {
    Keys::new(&RunId::new(run).expect("valid run id"))
}

/// Issue 3, item 5: the same scenario, N, draw, trial and mechanism give the
/// same document in process and on the wire, with 8 agent processes.
#[test]
fn launch_prints_what_simulate_prints_for_every_mechanism() {
    for (i, mechanism) in MECHANISMS.iter().enumerate() {
        let (draw, trial) = ((i % 2) as u32, 1);
        let expected = simulate(8, mechanism, draw, trial);
        let out = launch(8, mechanism, draw, trial, &[]).wait(RUN_TIMEOUT);
        assert!(out.status.success(), "{mechanism}: {}", text(&out.stderr));
        assert_eq!(text(&out.stdout), expected, "{mechanism}");
    }
}

/// Issue 3, item 6: a real router, the auctioneer and the agents as its
/// clients, as in the compose file.
#[test]
fn a_run_through_a_real_router_gives_the_same_answer() {
    let router = Router::start();
    let expected = simulate(8, "regret-iterative", 1, 0);
    let out = launch(
        8,
        "regret-iterative",
        1,
        0,
        &["--connect", &router.endpoint],
    )
    .wait(RUN_TIMEOUT);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout), expected);
}

/// With a hundred agents the allocation takes long enough to fan out that
/// the first agents report before the auctioneer's main task hears that the
/// step is done (the allocation goes out from the bid callback): no report
/// may be lost to that race, nor any round wait for a patient whose
/// discharge report was missed. The log shows neither `no-report` nor
/// `silent`, and the run is the simulator's.
#[test]
fn a_hundred_agents_lose_no_report() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let expected = simulate(100, "regret-iterative", 0, 1);
    let out = launch(
        100,
        "regret-iterative",
        0,
        1,
        &["--log", log.to_str().expect("utf-8 path")],
    )
    .wait(RUN_TIMEOUT);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout), expected);
    let log = std::fs::read_to_string(&log).expect("log");
    for line in log.lines() {
        let event: serde_json::Value = serde_json::from_str(line).expect("a JSON line");
        assert!(
            event["event"] != "no-report" && event["event"] != "silent",
            "{line}"
        );
    }
    assert!(parse_log(&log).finished);
}

fn auctioneer(run: &str, patients: u32, log: &Path, zenoh: &[&str], extra: &[&str]) -> Spawned {
    Spawned::new(
        "auctioneer",
        Command::new(bin("auctioneer"))
            .args(["--run", run, "--scenario", &demo_str()])
            .args(["--patients", &patients.to_string()])
            .args([
                "--draw",
                "0",
                "--trial",
                "0",
                "--mechanism",
                "regret-iterative",
            ])
            .arg("--log")
            .arg(log)
            .args(zenoh)
            .args(extra),
    )
}

fn agent(run: &str, patients: u32, patient: Option<u32>, endpoint: &str) -> Spawned {
    let mut command = Command::new(bin("agent"));
    command
        .args(["--run", run, "--scenario", &demo_str()])
        .args(["--patients", &patients.to_string()])
        .args(["--draw", "0", "--trial", "0", "--connect", endpoint]);
    if let Some(p) = patient {
        command.args(["--patient", &p.to_string()]);
    }
    Spawned::new(&format!("agent {patient:?}"), &mut command)
}

/// Issue 3, items 3, 6, 7 and 8: agents started without an index get one by
/// registration (as the compose file's scaled agents do), a second agent
/// claiming a taken index is refused, and the status queryable answers an
/// outside client.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn registration_hands_out_indices_and_refuses_a_taken_one() {
    let router = Router::start();
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let run = unique_run("register");
    let keys = keys(&run);
    let session = client(&router.endpoint).await;
    let ep = router.endpoint.as_str();
    let auctioneer = auctioneer(&run, 4, &log, &["--connect", ep], &["--pace-ms", "20"]);
    let first = agent(&run, 4, Some(0), ep);
    let joining = status_until(&session, &keys, Duration::from_secs(120), |s| {
        s.active.contains(&0)
    })
    .await;
    assert_eq!(joining.phase, "joining");
    assert_eq!(joining.mechanism, "regret-iterative");

    let duplicate = agent(&run, 4, Some(0), ep);
    let out = wait(duplicate).await;
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("patient 0 is taken"),
        "{}",
        text(&out.stderr)
    );

    let others: Vec<Spawned> = (0..3).map(|_| agent(&run, 4, None, ep)).collect();
    let running = status_until(&session, &keys, Duration::from_secs(120), |s| {
        s.phase == "running" && s.step >= 2
    })
    .await;
    assert_eq!(running.run, run);
    assert!(!running.allocations.is_empty(), "{running:?}");
    wait_ok(auctioneer).await;
    for a in std::iter::once(first).chain(others) {
        wait_ok(a).await;
    }
    let parsed = parse_log(&std::fs::read_to_string(&log).expect("log"));
    assert_log_matches_simulate(&parsed, 4, "regret-iterative", 0, 0);
    assert!(parsed.finished);
}

/// The `command:` list of one service of docker-compose.yml. The file is
/// checked by a real parser in CI (`docker-compose config`); this reads only
/// the flat lists it writes, `    command:` then `      - item` lines.
fn compose_command(compose: &str, service: &str) -> Vec<String> {
    let mut lines = compose
        .lines()
        .skip_while(|l| *l != format!("  {service}:"));
    lines.next().expect("the service is in docker-compose.yml");
    let mut in_command = false;
    let mut out = Vec::new();
    for line in lines {
        if !line.starts_with("    ") && !line.is_empty() {
            break;
        }
        if line.trim() == "command:" {
            in_command = true;
        } else if in_command {
            match line.trim().strip_prefix("- ") {
                Some(item) if line.starts_with("      ") => out.push(item.to_string()),
                _ => in_command = false,
            }
        }
    }
    assert!(!out.is_empty(), "no command list for {service}");
    out
}

/// Issue 3, item 7: the compose file's topology with real processes on
/// localhost: its auctioneer and agent commands, verbatim but for the
/// router's address and the paths, against `scenario router`, with as many
/// agents (started without an index) as the run has patients.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_compose_topology_runs_on_localhost() {
    let compose = std::fs::read_to_string(root().join("docker-compose.yml")).expect("compose file");
    let router = Router::start();
    let dir = tempfile::tempdir().expect("temp dir");
    let fix = |args: Vec<String>| -> Vec<String> {
        args.into_iter()
            .map(|a| {
                a.replace("tcp/router:7447", &router.endpoint)
                    .replace("/scenarios/", &format!("{}/scenarios/", root().display()))
                    .replace("/data/", &format!("{}/", dir.path().display()))
            })
            .collect()
    };
    let auctioneer_cmd = fix(compose_command(&compose, "auctioneer"));
    let agent_cmd = fix(compose_command(&compose, "agent"));
    assert_eq!(auctioneer_cmd[0], "auctioneer");
    assert_eq!(agent_cmd[0], "agent");
    assert!(
        !agent_cmd.iter().any(|a| a.starts_with("--patient=")),
        "{agent_cmd:?}"
    );
    let patients: u32 = agent_cmd
        .iter()
        .find_map(|a| a.strip_prefix("--patients="))
        .and_then(|n| n.parse().ok())
        .expect("--patients=N");
    let run = unique_run("compose");
    let run_flag = format!("--run={run}");
    let with_run = |args: &[String]| -> Vec<String> {
        args[1..]
            .iter()
            .map(|a| {
                if a.starts_with("--run=") {
                    run_flag.clone()
                } else {
                    a.clone()
                }
            })
            .collect()
    };
    let auctioneer = Spawned::new(
        "auctioneer",
        Command::new(bin("auctioneer")).args(with_run(&auctioneer_cmd)),
    );
    let agents: Vec<Spawned> = (0..patients)
        .map(|_| {
            Spawned::new(
                "agent",
                Command::new(bin("agent")).args(with_run(&agent_cmd)),
            )
        })
        .collect();
    wait_ok(auctioneer).await;
    for a in agents {
        wait_ok(a).await;
    }
    let flag = |name: &str| {
        auctioneer_cmd
            .iter()
            .find_map(|a| a.strip_prefix(&format!("--{name}=")).map(str::to_string))
            .unwrap_or_else(|| panic!("--{name}= in the auctioneer's command"))
    };
    let log = std::fs::read_to_string(flag("log")).expect("the allocation log");
    let parsed = parse_log(&log);
    assert!(parsed.finished);
    let draw: u32 = flag("draw").parse().expect("draw");
    let trial: u32 = flag("trial").parse().expect("trial");
    assert_log_matches_simulate(&parsed, patients, &flag("mechanism"), draw, trial);
}

/// Issue 3, item 3: an auctioneer whose agents never come ends with a clear
/// error naming who is missing.
#[test]
fn the_join_timeout_names_the_missing_agents() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().expect("port"));
    let out = auctioneer(
        &unique_run("join"),
        3,
        &log,
        &["--listen", &endpoint],
        &["--join-timeout", "1"],
    )
    .wait(RUN_TIMEOUT);
    assert_eq!(out.status.code(), Some(1));
    let err = text(&out.stderr);
    assert!(err.contains("join timeout"), "{err}");
    assert!(err.contains("patients [0, 1, 2]"), "{err}");
}

/// The pid of the agent process of `patient` in `run`, from /proc.
fn agent_pid(run: &str, patient: u32) -> Option<u32> {
    let want = ["--run", run, "--patient", &patient.to_string()];
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmdline
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let is_agent = args.first().is_some_and(|a| a.ends_with("/agent"));
        let has = |pair: &[&str]| args.windows(2).any(|w| w[0] == pair[0] && w[1] == pair[1]);
        if is_agent && has(&want[..2]) && has(&want[2..]) {
            return Some(pid);
        }
    }
    None
}

/// Issue 3, item 8: an agent killed with SIGKILL mid-run. The run finishes,
/// that patient takes no more resources, the log records when it left, and
/// the launch reports the failed process with a non-zero exit.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_killed_mid_run_is_out_for_good() {
    let router = Router::start();
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let run = unique_run("kill");
    let keys = keys(&run);
    let session = client(&router.endpoint).await;
    let log_arg = log.display().to_string();
    let launched = launch(
        8,
        "regret-iterative",
        0,
        0,
        &[
            "--connect",
            &router.endpoint,
            "--run",
            &run,
            "--log",
            &log_arg,
            "--pace-ms",
            "40",
        ],
    );
    status_until(&session, &keys, Duration::from_secs(120), |s| {
        s.phase == "running" && s.step >= 3
    })
    .await;
    let pid = agent_pid(&run, 3).expect("agent 3 runs");
    let kill = Command::new("kill")
        .args(["-KILL", &pid.to_string()])
        .status()
        .expect("kill runs");
    assert!(kill.success());
    let out = wait(launched).await;
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("agent 3 failed"), "{err}");
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON document");
    assert_eq!(doc["rewards"].as_array().map(Vec::len), Some(8));

    let parsed = parse_log(&std::fs::read_to_string(&log).expect("log"));
    assert!(parsed.finished, "the run finished");
    let left: Vec<u32> = parsed
        .departed
        .iter()
        .filter(|(p, _)| *p == 3)
        .map(|(_, t)| *t)
        .collect();
    assert_eq!(left.len(), 1, "{:?}", parsed.departed);
    let left_at = left[0];
    assert!(left_at >= 3, "left at step {left_at}");
    assert!(
        parsed.steps > left_at,
        "the run went on after step {left_at}"
    );
    let late: Vec<_> = parsed
        .allocations
        .iter()
        .filter(|(t, g)| g.patient == 3 && *t > left_at)
        .collect();
    assert!(
        late.is_empty(),
        "patient 3 was granted {late:?} after leaving"
    );
}

/// Payloads that must never do anything but be dropped.
fn bad_payloads(valid: &[u8], wrong_kind: &Message) -> Vec<Vec<u8>> {
    let mut wrong_version = valid.to_vec();
    wrong_version[2] = wrong_version[2].wrapping_add(1);
    let mut oversized = valid[..HEADER_BYTES].to_vec();
    oversized.resize(MAX_MESSAGE_BYTES + 1000, 0xAB);
    vec![
        Vec::new(),
        b"not a message".to_vec(),
        valid[..valid.len() - 1].to_vec(),
        valid[..HEADER_BYTES + 1].to_vec(),
        wrong_version,
        oversized,
        encode(wrong_kind).expect("encode"),
    ]
}

/// Floods every key the auctioneer and the agents read with bad payloads
/// until `stop`.
async fn inject(session: Session, keys: Keys, n: u32, stop: Arc<AtomicBool>) {
    let finish = Message::Finish(Finish { steps: 0 });
    let report = Message::Report(Report {
        patient: 0,
        step: 0,
        reward: 1.0,
        health: Health::Sick,
        discharged: false,
    });
    let announce = Message::Announce(Announce {
        step: 0,
        round: 0,
        ask: Ask::Iterative(BidKind::Regret),
        free: vec![0],
        granted: Vec::new(),
    });
    let alloc = Message::Allocation(Allocation {
        step: 0,
        grants: Vec::new(),
    });
    let nan_bid = |p: u32| {
        Message::Answer(Answer {
            step: 0,
            round: 0,
            patient: p,
            bids: vec![Bid {
                patient: p,
                resource: 0,
                amount: f64::NAN,
            }],
            more: false,
            attributes: None,
        })
    };
    let mut targets: Vec<(String, Vec<Vec<u8>>)> = vec![
        // The agents read these two keys.
        (
            keys.announce(),
            bad_payloads(&encode(&announce).expect("encode"), &report),
        ),
        (
            keys.alloc(),
            bad_payloads(&encode(&alloc).expect("encode"), &announce),
        ),
    ];
    for p in 0..n {
        let mut bid = bad_payloads(&encode(&nan_bid(p)).expect("encode"), &finish);
        bid.push(encode(&nan_bid(p)).expect("encode"));
        // Another patient's answer on this patient's key.
        bid.push(encode(&nan_bid((p + 1) % n)).expect("encode"));
        targets.push((keys.bid(p), bid));
        targets.push((
            keys.report(p),
            bad_payloads(&encode(&report).expect("encode"), &alloc),
        ));
    }
    let register = Message::Register(Register {
        claim: Some(0),
        nonce: 1,
        run: protocol::wire::RunCheck {
            seed: 0,
            patients: 0,
            resources: 0,
            pathway_length: 0,
            horizon: 0,
            draw: 0,
            trial: 0,
        },
    });
    let register_payloads = bad_payloads(&encode(&register).expect("encode"), &finish);
    // A bogus registrar: every agent's registration query also gets these
    // replies, which it must drop while it takes the auctioneer's.
    let replies = register_payloads.clone();
    let _bogus_registrar = session
        .declare_queryable(keys.register())
        .callback(move |query| {
            for payload in &replies {
                let _ = query
                    .reply(query.key_expr().clone(), payload.clone())
                    .wait();
            }
        })
        .await
        .expect("declare a queryable");

    while !stop.load(Ordering::Relaxed) {
        for (key, payloads) in &targets {
            for payload in payloads {
                let _ = session.put(key, payload.clone()).await;
            }
        }
        for payload in &register_payloads {
            let _ = session
                .get(keys.register())
                .payload(payload.clone())
                .timeout(Duration::from_millis(200))
                .await;
        }
        let _ = session
            .get(keys.register())
            .timeout(Duration::from_millis(200))
            .await;
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
}

/// Runs a paced launch of 8 agents through a router while `inject` runs,
/// and returns its output and the auctioneer's log.
async fn launch_under_fire(mechanism: &str, garbage: bool, replay: bool) -> (Output, String) {
    let router = Router::start();
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let run = unique_run("fire");
    let keys = keys(&run);
    let session = client(&router.endpoint).await;
    let stop = Arc::new(AtomicBool::new(false));
    let injector = if garbage {
        Some(tokio::spawn(inject(
            session.clone(),
            keys.clone(),
            8,
            stop.clone(),
        )))
    } else {
        None
    };
    let replayer = if replay {
        Some(tokio::spawn(inject_replays_only(
            session.clone(),
            keys.clone(),
            stop.clone(),
        )))
    } else {
        None
    };
    let log_arg = log.display().to_string();
    let launched = launch(
        8,
        mechanism,
        0,
        1,
        &[
            "--connect",
            &router.endpoint,
            "--run",
            &run,
            "--log",
            &log_arg,
            "--pace-ms",
            "15",
        ],
    );
    let out = wait(launched).await;
    stop.store(true, Ordering::Relaxed);
    for task in [injector, replayer].into_iter().flatten() {
        tokio::time::timeout(Duration::from_secs(30), task)
            .await
            .expect("the injector stops")
            .expect("the injector does not panic");
    }
    let text = std::fs::read_to_string(&log).expect("log");
    (out, text)
}

/// Republishes every real bid twice: at once (a duplicate of the current
/// round) and 60 ms later (a bid for an earlier round, by then).
async fn inject_replays_only(session: Session, keys: Keys, stop: Arc<AtomicBool>) {
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    let _subscriber = session
        .declare_subscriber(keys.bids())
        .callback(move |sample| {
            let _ = tx.send((
                sample.key_expr().as_str().to_string(),
                sample.payload().to_bytes().into_owned(),
            ));
        })
        .await
        .expect("subscribe to bids");
    while !stop.load(Ordering::Relaxed) {
        let Ok(Some((key, payload))) =
            tokio::time::timeout(Duration::from_millis(100), rx.recv()).await
        else {
            continue;
        };
        let _ = session.put(&key, payload.clone()).await;
        let s = session.clone();
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(60)).await;
            let _ = s.put(&key, payload).await;
        });
    }
}

fn finish_line(log: &str) -> serde_json::Value {
    log.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["event"] == "finish")
        .expect("a finish line")
}

/// Issue 3, item 8: malformed, truncated, oversized, wrong-version and
/// wrong-kind payloads on every key the auctioneer and the agents read are
/// logged, counted and dropped; no process crashes and the result is the
/// in-process one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_payloads_on_every_key_are_dropped_and_change_nothing() {
    for mechanism in ["regret-iterative", "sickest-first"] {
        let expected = simulate(8, mechanism, 0, 1);
        let (out, log) = launch_under_fire(mechanism, true, false).await;
        let err = text(&out.stderr);
        assert!(out.status.success(), "{mechanism}: {err}");
        assert_eq!(text(&out.stdout), expected, "{mechanism}");
        let finish = finish_line(&log);
        assert!(finish["dropped"].as_u64() > Some(0), "{finish}");
        // Each reader logged drops on its own keys.
        for key in ["/announce", "/alloc", "/bid/", "/report/", "/register"] {
            assert!(
                err.contains("dropped message") && err.contains(key),
                "{mechanism}: no drop logged on {key}: {err}"
            );
        }
    }
}

/// Issue 3, item 8: registration replies are read by the agents too. An
/// agent that only ever hears a bogus registrar drops every reply, keeps
/// asking, and gives up at its join timeout with a clear error.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_drops_bogus_registration_replies() {
    let router = Router::start();
    let run = unique_run("bogus");
    let keys = keys(&run);
    let session = client(&router.endpoint).await;
    let valid = encode(&Message::Finish(Finish { steps: 1 })).expect("encode");
    let replies = bad_payloads(&valid, &Message::Finish(Finish { steps: 1 }));
    let n_replies = replies.len();
    let _bogus = session
        .declare_queryable(keys.register())
        .callback(move |query| {
            for payload in &replies {
                let _ = query
                    .reply(query.key_expr().clone(), payload.clone())
                    .wait();
            }
        })
        .await
        .expect("declare a queryable");
    let lone = Spawned::new(
        "agent",
        Command::new(bin("agent"))
            .args(["--run", &run, "--scenario", &demo_str()])
            .args(["--patients", "4", "--draw", "0", "--trial", "0"])
            .args(["--patient", "1", "--join-timeout", "3"])
            .args(["--connect", &router.endpoint]),
    );
    let out = wait(lone).await;
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("no auctioneer answered"), "{err}");
    // The first few drops of a key are logged in full, then one in a
    // thousand: the count in the last line logged shows they were counted.
    let logged = err.matches("a reply: ").count() + err.matches("in a reply").count();
    assert!(
        logged >= 3,
        "{n_replies} bad replies per query, {logged} logged: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

/// Issue 3, item 8: a duplicate bid, and a bid for an earlier round, are
/// ignored and change nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn duplicate_and_late_bids_are_ignored() {
    let expected = simulate(8, "regret-iterative", 0, 1);
    let (out, log) = launch_under_fire("regret-iterative", false, true).await;
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout), expected);
    let finish = finish_line(&log);
    assert!(finish["ignored"].as_u64() > Some(0), "{finish}");
    assert_eq!(finish["dropped"].as_u64(), Some(0), "{finish}");
}

/// Bad flags fail before anything starts, naming the flag and the value.
#[test]
fn bad_launch_and_agent_flags_are_named() {
    let demo = demo_str();
    let cases: Vec<(PathBuf, Vec<&str>, &str)> = vec![
        (
            bin("scenario"),
            vec![
                "launch",
                &demo,
                "--patients",
                "2",
                "--mechanism",
                "lottery",
                "--draw",
                "0",
                "--trial",
                "0",
            ],
            "\"lottery\"",
        ),
        (
            bin("scenario"),
            vec![
                "launch",
                &demo,
                "--patients",
                "2",
                "--mechanism",
                "uct",
                "--draw",
                "0",
                "--trial",
                "0",
            ],
            "centralised",
        ),
        (
            bin("scenario"),
            vec![
                "launch",
                &demo,
                "--patients",
                "2",
                "--mechanism",
                "fcfs",
                "--draw",
                "9",
                "--trial",
                "0",
            ],
            "--draw: 9",
        ),
        (
            bin("scenario"),
            vec![
                "launch",
                &demo,
                "--patients",
                "2",
                "--mechanism",
                "fcfs",
                "--draw",
                "0",
                "--trial",
                "0",
                "--connect",
                "localhost",
            ],
            "\"localhost\"",
        ),
        (
            bin("scenario"),
            vec![
                "launch",
                &demo,
                "--patients",
                "2",
                "--mechanism",
                "fcfs",
                "--draw",
                "0",
                "--trial",
                "0",
                "--run",
                "a/b",
            ],
            "--run",
        ),
        (
            bin("agent"),
            vec![
                "--run",
                "r",
                "--scenario",
                &demo,
                "--patients",
                "4",
                "--draw",
                "0",
                "--trial",
                "0",
                "--patient",
                "4",
                "--connect",
                "tcp/127.0.0.1:1",
            ],
            "--patient: 4",
        ),
        (
            bin("auctioneer"),
            vec![
                "--run",
                "r",
                "--scenario",
                &demo,
                "--patients",
                "4",
                "--draw",
                "0",
                "--trial",
                "0",
                "--mechanism",
                "fcfs",
            ],
            "--listen",
        ),
    ];
    for (program, args, word) in cases {
        let out = Command::new(&program).args(&args).output().expect("runs");
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(word), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

/// Issue 3, item 2: an agent can be given its patient model as a file
/// instead of rebuilding it from the scenario; given the model the scenario
/// draws (`agent --print-model`), the run is the in-process one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_plans_with_a_model_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    let print = Command::new(bin("agent"))
        .args(["--run", "r", "--scenario", &demo_str()])
        .args(["--patients", "2", "--draw", "0", "--trial", "0"])
        .args(["--patient", "1", "--print-model"])
        .output()
        .expect("agent runs");
    assert!(print.status.success(), "{}", text(&print.stderr));
    let model_file = dir.path().join("patient-1.json");
    std::fs::write(&model_file, &print.stdout).expect("write the model");

    // A model that does not fit the run is refused, naming the field.
    let mut bad: serde_json::Value = serde_json::from_slice(&print.stdout).expect("json");
    bad["pathway"][0] = serde_json::json!(9);
    let bad_file = dir.path().join("bad.json");
    std::fs::write(&bad_file, bad.to_string()).expect("write");
    let out = Command::new(bin("agent"))
        .args(["--run", "r", "--scenario", &demo_str()])
        .args([
            "--patients",
            "2",
            "--draw",
            "0",
            "--trial",
            "0",
            "--patient",
            "1",
        ])
        .arg("--model")
        .arg(&bad_file)
        .args(["--connect", "tcp/127.0.0.1:1"])
        .output()
        .expect("agent runs");
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("`pathway`") && err.contains("resource 9"),
        "{err}"
    );

    let router = Router::start();
    let run = unique_run("model");
    let log = dir.path().join("alloc.jsonl");
    let ep = router.endpoint.as_str();
    let auctioneer = auctioneer(&run, 2, &log, &["--connect", ep], &[]);
    let plain = agent(&run, 2, Some(0), ep);
    let from_file = Spawned::new(
        "agent with a model file",
        Command::new(bin("agent"))
            .args(["--run", &run, "--scenario", &demo_str()])
            .args([
                "--patients",
                "2",
                "--draw",
                "0",
                "--trial",
                "0",
                "--patient",
                "1",
            ])
            .arg("--model")
            .arg(&model_file)
            .args(["--connect", ep]),
    );
    for p in [auctioneer, plain, from_file] {
        wait_ok(p).await;
    }
    let parsed = parse_log(&std::fs::read_to_string(&log).expect("log"));
    assert_log_matches_simulate(&parsed, 2, "regret-iterative", 0, 0);
}

/// Issue 3, item 3: an agent that is frozen (SIGSTOP) keeps its liveliness
/// token for the link lease, so it is not gone: each round waits for it
/// until the round's deadline, then takes it as resigned. Once thawed it
/// catches up, its late answers are ignored, and the run finishes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frozen_agent_is_resigned_at_the_round_deadline() {
    let router = Router::start();
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let run = unique_run("frozen");
    let keys = keys(&run);
    let session = client(&router.endpoint).await;
    let ep = router.endpoint.as_str();
    let auctioneer = auctioneer(
        &run,
        4,
        &log,
        &["--connect", ep],
        // Steps at least 100 ms apart: patient 1 (which cannot be discharged
        // before step 4) is still active when it is frozen at step 2 or so.
        &[
            "--round-timeout-ms",
            "300",
            "--report-timeout-ms",
            "300",
            "--pace-ms",
            "100",
        ],
    );
    let agents: Vec<Spawned> = (0..4).map(|p| agent(&run, 4, Some(p), ep)).collect();
    status_until(&session, &keys, Duration::from_secs(120), |s| {
        s.phase == "running" && s.step >= 2
    })
    .await;
    let pid = agent_pid(&run, 1).expect("agent 1 runs").to_string();
    let signal = |sig: &str| {
        let ok = Command::new("kill")
            .args([sig, &pid])
            .status()
            .expect("kill runs")
            .success();
        assert!(ok, "kill {sig} {pid}");
    };
    signal("-STOP");
    tokio::time::sleep(Duration::from_millis(1500)).await;
    signal("-CONT");
    wait_ok(auctioneer).await;
    for a in agents {
        wait_ok(a).await;
    }
    let log = std::fs::read_to_string(&log).expect("log");
    let events: Vec<serde_json::Value> = log
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    assert!(
        events
            .iter()
            .any(|e| e["event"] == "silent" && e["patient"] == 1),
        "{log}"
    );
    assert!(!events.iter().any(|e| e["event"] == "left"), "{log}");
    assert!(parse_log(&log).finished);
}

//! The networked system as real processes: `scenario deploy`, `scenario
//! launch`, `scenario router`, `agent` and `auctioneer` on loopback TCP,
//! multicast scouting off, ports from the OS. Every wait has a generous timeout, and nothing
//! here measures speed (that is `netbench`'s job).

use crate::support::{bin, root};
use net::{Mode, ZenohArgs};
use protocol::codec::{encode, HEADER_BYTES, MAX_MESSAGE_BYTES};
use protocol::keys::{Keys, RunId};
use protocol::wire::{
    Allocation, Announce, Answer, Ask, Finish, Message, Register, Report, Status,
};
use protocol::{Bid, BidKind, Health};
use scenario::launch::{free_port, parse_log, ParsedLog};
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
        net::open(&ZenohArgs::client(endpoint), Mode::Client),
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

/// A deployment of the demo ward written by `scenario deploy` into a
/// temporary directory, with a run id of its own.
struct Deployed {
    dir: tempfile::TempDir,
    run: String,
}

impl Deployed {
    fn ward(&self) -> PathBuf {
        self.dir.path().join("ward.json")
    }

    fn card(&self, patient: u32) -> PathBuf {
        self.dir.path().join(format!("patient-{patient}.json"))
    }

    fn keys(&self) -> Keys {
        keys(&self.run)
    }
}

/// `scenario deploy` of the demo scenario.
fn deploy(tag: &str, patients: u32, mechanism: &str, draw: u32, trial: u32) -> Deployed {
    let dir = tempfile::tempdir().expect("temp dir");
    let run = unique_run(tag);
    let out = Command::new(bin("scenario"))
        .args([
            "deploy",
            &demo_str(),
            "--mechanism",
            mechanism,
            "--run",
            &run,
        ])
        .args(["--patients", &patients.to_string()])
        .args(["--draw", &draw.to_string(), "--trial", &trial.to_string()])
        .arg("--out")
        .arg(dir.path())
        .output()
        .expect("deploy runs");
    assert!(out.status.success(), "deploy: {}", text(&out.stderr));
    Deployed { dir, run }
}

fn auctioneer(dep: &Deployed, log: &Path, zenoh: &[&str], extra: &[&str]) -> Spawned {
    Spawned::new(
        "auctioneer",
        Command::new(bin("auctioneer"))
            .arg("--ward")
            .arg(dep.ward())
            .arg("--log")
            .arg(log)
            .args(zenoh)
            .args(extra),
    )
}

fn agent(dep: &Deployed, patient: u32, endpoint: &str) -> Spawned {
    Spawned::new(
        &format!("agent {patient}"),
        Command::new(bin("agent"))
            .arg("--card")
            .arg(dep.card(patient))
            .args(["--connect", endpoint]),
    )
}

/// Issue 9: the auctioneer and the agents run from a deployment alone
/// (the scenario file it came from is gone by then); a second agent with a
/// card already registered is refused, and so is an agent whose card is of
/// another ward; the status queryable answers an outside client.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn registration_takes_each_card_once_and_refuses_another_ward() {
    let router = Router::start();
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    // Deploy from a copy of the scenario, then remove the copy: nothing the
    // processes do can read it.
    let copy = dir.path().join("ward-scenario.toml");
    std::fs::copy(demo(), &copy).expect("copy the scenario");
    let deploy_dir = dir.path().join("deploy");
    let run = unique_run("register");
    let out = Command::new(bin("scenario"))
        .arg("deploy")
        .arg(&copy)
        .args(["--patients", "4", "--mechanism", "regret-iterative"])
        .args(["--draw", "0", "--trial", "0", "--run", &run])
        .arg("--out")
        .arg(&deploy_dir)
        .output()
        .expect("deploy runs");
    assert!(out.status.success(), "{}", text(&out.stderr));
    std::fs::remove_file(&copy).expect("remove the copy");
    let card = |p: u32| deploy_dir.join(format!("patient-{p}.json"));
    let keys = keys(&run);
    let session = client(&router.endpoint).await;
    let ep = router.endpoint.as_str();
    let auctioneer = Spawned::new(
        "auctioneer",
        Command::new(bin("auctioneer"))
            .arg("--ward")
            .arg(deploy_dir.join("ward.json"))
            .arg("--log")
            .arg(&log)
            .args(["--connect", ep, "--pace-ms", "20"]),
    );
    let start = |p: u32, path: &Path| {
        Spawned::new(
            &format!("agent {p}"),
            Command::new(bin("agent"))
                .arg("--card")
                .arg(path)
                .args(["--connect", ep]),
        )
    };
    let first = start(0, &card(0));
    let joining = status_until(&session, &keys, Duration::from_secs(120), |s| {
        s.active.contains(&0)
    })
    .await;
    assert_eq!(joining.phase, "joining");
    assert_eq!(joining.mechanism, "regret-iterative");

    let duplicate = wait(start(0, &card(0))).await;
    assert_eq!(
        duplicate.status.code(),
        Some(1),
        "{}",
        text(&duplicate.stderr)
    );
    assert!(
        text(&duplicate.stderr).contains("patient 0 is taken"),
        "{}",
        text(&duplicate.stderr)
    );
    // The same run id and sizes, another mechanism: another ward digest.
    let other = tempfile::tempdir().expect("temp dir");
    let out = Command::new(bin("scenario"))
        .args([
            "deploy",
            &demo_str(),
            "--patients",
            "4",
            "--mechanism",
            "fcfs",
        ])
        .args(["--draw", "0", "--trial", "0", "--run", &run])
        .arg("--out")
        .arg(other.path())
        .output()
        .expect("deploy runs");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stranger = wait(start(1, &other.path().join("patient-1.json"))).await;
    let err = text(&stranger.stderr);
    assert_eq!(stranger.status.code(), Some(1), "{err}");
    assert!(
        err.contains("refused") && err.contains("ward digest"),
        "{err}"
    );

    let others: Vec<Spawned> = (1..4).map(|p| start(p, &card(p))).collect();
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

/// A flat list (`command:` or `volumes:`) of one service of a compose
/// file. The files are checked by a real parser in CI (`docker-compose
/// config`); this reads only the flat lists they hold, `    KEY:` then
/// `      - item` lines.
fn compose_list(compose: &str, service: &str, key: &str) -> Vec<String> {
    let mut lines = compose
        .lines()
        .skip_while(|l| *l != format!("  {service}:"));
    lines
        .next()
        .unwrap_or_else(|| panic!("no service {service} in {compose}"));
    let mut inside = false;
    let mut out = Vec::new();
    for line in lines {
        if !line.starts_with("    ") && !line.is_empty() {
            break;
        }
        if line.trim() == format!("{key}:") {
            inside = true;
        } else if inside {
            match line.trim().strip_prefix("- ") {
                Some(item) if line.starts_with("      ") => out.push(item.to_string()),
                _ => inside = false,
            }
        }
    }
    out
}

/// Issue 9, item 7 (and issue 3, item 7): the compose deployment with
/// real processes on localhost: the auctioneer's command from
/// docker-compose.yml and each patient service's command from the override
/// `scenario deploy` writes, verbatim but for the router's address and the
/// container paths, which become the host paths of their read-only volumes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_compose_deployment_runs_on_localhost() {
    let compose = std::fs::read_to_string(root().join("docker-compose.yml")).expect("compose file");
    let router = Router::start();
    let data = tempfile::tempdir().expect("temp dir");
    let dep = deploy("compose", 10, "regret-iterative", 0, 0);
    let over = std::fs::read_to_string(dep.dir.path().join("compose.yml")).expect("override");
    // Each service's volumes, `HOST:CONTAINER:ro`, as a path map.
    let volumes = |service: &str| -> Vec<(String, String)> {
        compose_list(&over, service, "volumes")
            .iter()
            .map(|v| {
                let parts: Vec<&str> = v.split(':').collect();
                assert_eq!(parts.len(), 3, "{v}");
                assert_eq!(parts[2], "ro", "{v}: read-only");
                (parts[1].to_string(), parts[0].to_string())
            })
            .collect()
    };
    let fix = |args: Vec<String>, mounts: &[(String, String)]| -> Vec<String> {
        args.into_iter()
            .skip(1)
            .map(|a| {
                let mut a = a
                    .replace("tcp/router:7447", &router.endpoint)
                    .replace("/data/", &format!("{}/", data.path().display()));
                for (inside, host) in mounts {
                    a = a.replace(inside.as_str(), host);
                }
                a
            })
            .collect()
    };
    let auctioneer_cmd = compose_list(&compose, "auctioneer", "command");
    assert_eq!(auctioneer_cmd[0], "auctioneer");
    let ward_mounts = volumes("auctioneer");
    assert_eq!(ward_mounts.len(), 1, "the auctioneer sees the ward only");
    assert!(ward_mounts[0].1.ends_with("/ward.json"), "{ward_mounts:?}");
    let auctioneer_args = fix(auctioneer_cmd, &ward_mounts);
    let auctioneer = Spawned::new(
        "auctioneer",
        Command::new(bin("auctioneer")).args(&auctioneer_args),
    );
    let mut agents = Vec::new();
    for p in 0..10 {
        let service = format!("patient-{p}");
        let mounts = volumes(&service);
        assert_eq!(mounts.len(), 1, "{service} sees its own card only");
        assert!(
            mounts[0].1.ends_with(&format!("/patient-{p}.json")),
            "{mounts:?}"
        );
        let cmd = compose_list(&over, &service, "command");
        assert_eq!(cmd[0], "agent");
        agents.push(Spawned::new(
            &service,
            Command::new(bin("agent")).args(fix(cmd, &mounts)),
        ));
    }
    assert!(
        !over.contains("  agent:"),
        "no scaled agent service is left: {over}"
    );
    wait_ok(auctioneer).await;
    for a in agents {
        wait_ok(a).await;
    }
    let log_flag = auctioneer_args
        .iter()
        .find_map(|a| a.strip_prefix("--log="))
        .expect("--log= in the auctioneer's command");
    let parsed = parse_log(&std::fs::read_to_string(log_flag).expect("the allocation log"));
    assert!(parsed.finished);
    assert_log_matches_simulate(&parsed, 10, "regret-iterative", 0, 0);
}

/// Issue 3, item 3: an auctioneer whose agents never come ends with a clear
/// error naming who is missing.
#[test]
fn the_join_timeout_names_the_missing_agents() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().expect("port"));
    let dep = deploy("join", 3, "regret-iterative", 0, 0);
    let out = auctioneer(
        &dep,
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

/// The pid of the agent process of `patient` in `run`, from /proc: an
/// `agent` whose `--card` is that patient's card of that run.
fn agent_pid(run: &str, patient: u32) -> Option<u32> {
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
        let Some(card) = args.windows(2).find(|w| w[0] == "--card").map(|w| &w[1]) else {
            continue;
        };
        let Ok(text) = std::fs::read_to_string(card) else {
            continue;
        };
        let Ok(doc) = serde_json::from_str::<serde_json::Value>(&text) else {
            continue;
        };
        if is_agent && doc["ward"]["run"] == run && doc["patient"] == patient {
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
        claim: 0,
        nonce: 1,
        run: protocol::wire::RunCheck {
            ward: [0; 32],
            patients: 0,
            resources: 0,
            pathway_length: 0,
            horizon: 0,
        },
    });
    let register_payloads = bad_payloads(&encode(&register).expect("encode"), &finish);
    // A bogus registrar: every agent's registration query also gets these
    // replies, which it must drop while it takes the auctioneer's.
    let replies = register_payloads.clone();
    let _bogus_registrar = session
        .declare_queryable(keys.registrations())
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
                .get(keys.register(0))
                .payload(payload.clone())
                .timeout(Duration::from_millis(200))
                .await;
        }
        let _ = session
            .get(keys.register(1))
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
    let dep = deploy("bogus", 4, "regret-iterative", 0, 0);
    let keys = dep.keys();
    let session = client(&router.endpoint).await;
    let valid = encode(&Message::Finish(Finish { steps: 1 })).expect("encode");
    let replies = bad_payloads(&valid, &Message::Finish(Finish { steps: 1 }));
    let n_replies = replies.len();
    let _bogus = session
        .declare_queryable(keys.registrations())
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
            .arg("--card")
            .arg(dep.card(1))
            .args(["--join-timeout", "3"])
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
    let dep = deploy("flags", 4, "fcfs", 0, 0);
    let good_card = dep.card(0).display().to_string();
    let good_ward = dep.ward().display().to_string();
    let mut card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dep.card(0)).expect("card")).expect("json");
    card["health_uniforms"][2] = serde_json::json!(7.0);
    let bad_card = dep.dir.path().join("bad-card.json");
    std::fs::write(&bad_card, card.to_string()).expect("write");
    let bad_card = bad_card.display().to_string();
    let mut ward: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dep.ward()).expect("ward")).expect("json");
    ward["horizon"] = serde_json::json!(1000);
    let bad_ward = dep.dir.path().join("bad-ward.json");
    std::fs::write(&bad_ward, ward.to_string()).expect("write");
    let bad_ward = bad_ward.display().to_string();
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
            vec!["--card", "/nonexistent/patient-0.json"],
            "--card: /nonexistent/patient-0.json: cannot read the file",
        ),
        (
            bin("agent"),
            vec!["--card", &bad_card, "--connect", "tcp/127.0.0.1:1"],
            "field `health_uniforms[2]`: 7 is not in [0, 1)",
        ),
        (
            bin("agent"),
            vec!["--card", &good_card, "--connect", "localhost"],
            "\"localhost\"",
        ),
        (
            bin("agent"),
            vec!["--run", "r", "--scenario", &demo],
            "--run",
        ),
        (bin("auctioneer"), vec!["--ward", &good_ward], "--listen"),
        (
            bin("auctioneer"),
            vec!["--ward", &bad_ward, "--listen", "tcp/127.0.0.1:1"],
            "field `digest`",
        ),
        (
            bin("auctioneer"),
            vec!["--ward", &good_card, "--listen", "tcp/127.0.0.1:1"],
            "unknown field `ward`",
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

/// Issue 9: a patient's model can be given as a file (`--model P=FILE`,
/// for `deploy` and `launch`) instead of the one the scenario draws; given
/// the drawn one (a card's `model` field), the run is the in-process one,
/// and a model that does not fit the run is refused, naming the field.
#[test]
fn a_patient_can_be_given_a_model_file() {
    let dep = deploy("model", 2, "regret-iterative", 0, 0);
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dep.card(1)).expect("card")).expect("json");
    let model_file = dep.dir.path().join("model-1.json");
    std::fs::write(&model_file, card["model"].to_string()).expect("write the model");
    let spec = format!("1={}", model_file.display());
    let out = launch(2, "regret-iterative", 0, 0, &["--model", &spec]).wait(RUN_TIMEOUT);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout), simulate(2, "regret-iterative", 0, 0));

    let mut bad = card["model"].clone();
    bad["pathway"][0] = serde_json::json!(9);
    let bad_file = dep.dir.path().join("bad.json");
    std::fs::write(&bad_file, bad.to_string()).expect("write");
    for (spec, word) in [
        (
            format!("1={}", bad_file.display()),
            "field `pathway[0]`: resource 9".to_string(),
        ),
        (
            format!("2={}", model_file.display()),
            "patient \"2\" is not an index below --patients 2".to_string(),
        ),
        ("1".to_string(), "expected PATIENT=FILE".to_string()),
        (
            format!("0={}", dep.card(0).display()),
            "unknown field `format`".to_string(),
        ),
    ] {
        let out = launch(2, "regret-iterative", 0, 0, &["--model", &spec]).wait(RUN_TIMEOUT);
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{spec}: {err}");
        assert!(
            err.contains("--model") && err.contains(&word),
            "{spec}: {err}"
        );
    }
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
    let dep = deploy("frozen", 4, "regret-iterative", 0, 0);
    let keys = dep.keys();
    let session = client(&router.endpoint).await;
    let ep = router.endpoint.as_str();
    let auctioneer = auctioneer(
        &dep,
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
    let agents: Vec<Spawned> = (0..4).map(|p| agent(&dep, p, ep)).collect();
    status_until(&session, &keys, Duration::from_secs(120), |s| {
        s.phase == "running" && s.step >= 2
    })
    .await;
    let pid = agent_pid(&dep.run, 1).expect("agent 1 runs").to_string();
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

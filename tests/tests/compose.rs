//! The compose deployment with real containers: docker-compose.yml, the
//! override `scenario deploy` writes and the project's image, run by
//! `docker-compose` against this machine's Docker engine. Each test is a
//! compose project of its own (its deployment and its `AUCMDP_OUT` in a
//! temporary directory), taken down at the end whatever happened; the
//! tests run one at a time (the router's port on the host's loopback is
//! the compose file's, 7447).
//!
//! One test reads the override as text and runs everywhere; the others
//! start containers and are ignored by the ordinary test run:
//! `.ci/compose` makes the base image where it cannot be pulled, builds
//! the image (`aucmdp:latest`) and runs them with
//! `cargo test -p tests --locked compose:: -- --ignored --test-threads=1`.
//! Run so without a Docker engine, each fails saying `compose suite:
//! skipped (no Docker engine)`: a suite that could not run never passes.
//!
//! The router is the one `AUCMDP_ROUTER` names (docker-compose.yml), by
//! default `zenohd` where the stock `eclipse/zenoh:1.10.2` image is in the
//! engine and `scenario` (the project's own router) where it is not.

use crate::support::{bin, root};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// One compose project at a time: they share the router's host port.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

const IMAGE: &str = "aucmdp:latest";
const ZENOH_IMAGE: &str = "eclipse/zenoh:1.10.2";

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn run(command: &mut Command) -> Output {
    command
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("running {command:?}: {e}"))
}

fn docker(args: &[&str]) -> Output {
    run(Command::new("docker").args(args))
}

/// `docker ARGS`, which must succeed; its stdout.
fn docker_ok(args: &[&str]) -> String {
    let out = docker(args);
    assert!(
        out.status.success(),
        "docker {args:?}: {:?}\n{}",
        out.status,
        text(&out.stderr)
    );
    text(&out.stdout)
}

/// The engine answers and the image is built, or the test fails saying
/// why (a compose test that cannot run does not pass).
fn engine_and_image() {
    let info = Command::new("docker")
        .args(["info", "--format", "{{.ServerVersion}}"])
        .stdin(Stdio::null())
        .output();
    if !info.is_ok_and(|o| o.status.success()) {
        panic!("compose suite: skipped (no Docker engine)");
    }
    assert!(
        docker(&["image", "inspect", IMAGE]).status.success(),
        "no {IMAGE} in the engine: build it (.ci/compose, or docker-compose build)"
    );
}

/// The router the compose file is to run: AUCMDP_ROUTER if set, else the
/// stock image where the engine has it and the project's own where not.
fn router_kind() -> String {
    match std::env::var("AUCMDP_ROUTER") {
        Ok(kind) if !kind.is_empty() => kind,
        _ if docker(&["image", "inspect", ZENOH_IMAGE]).status.success() => "zenohd".to_string(),
        _ => "scenario".to_string(),
    }
}

/// `scenario ARGS` on the host (the tests' own build of the same source).
fn scenario_ok(args: &[&str]) -> String {
    let out = run(Command::new(bin("scenario")).args(args).current_dir(root()));
    assert!(
        out.status.success(),
        "scenario {args:?}: {:?}\n{}",
        out.status,
        text(&out.stderr)
    );
    text(&out.stdout)
}

/// A container's state, from `docker inspect`.
#[derive(Debug)]
struct State {
    status: String,
    exit_code: i64,
    restarts: u64,
}

/// One compose project: a deployment of one trial and its containers.
struct Project {
    name: String,
    /// Holds `deploy/` and `out/`.
    dir: tempfile::TempDir,
    router: String,
    /// Compose files of the repository's between docker-compose.yml and
    /// the deployment's override.
    files: Vec<PathBuf>,
    /// Compose files of the test's own over the deployment's override.
    extra: Vec<PathBuf>,
    _one: std::sync::MutexGuard<'static, ()>,
}

impl Project {
    /// Deploys `scenario_file` (10 patients, regret-iterative, draw 0,
    /// trial 0) into a fresh directory, as a compose project `name`.
    fn deploy(name: &str, scenario_file: &str) -> Project {
        Project::deploy_with(name, scenario_file, &[])
    }

    /// [`Project::deploy`] with more flags of `scenario deploy`.
    fn deploy_with(name: &str, scenario_file: &str, flags: &[&str]) -> Project {
        let one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        engine_and_image();
        let dir = tempfile::Builder::new()
            .prefix("aucmdp-compose-")
            .tempdir()
            .expect("temp dir");
        let project = Project {
            name: format!("aucmdp-test-{name}-{}", std::process::id()),
            dir,
            router: router_kind(),
            files: Vec::new(),
            extra: Vec::new(),
            _one: one,
        };
        let deploy = project.deploy_dir();
        let deploy_arg = deploy.display().to_string();
        let mut args = vec![
            "deploy",
            scenario_file,
            "--patients",
            "10",
            "--mechanism",
            "regret-iterative",
            "--draw",
            "0",
            "--trial",
            "0",
            "--out",
            &deploy_arg,
        ];
        args.extend_from_slice(flags);
        scenario_ok(&args);
        std::fs::create_dir(project.out_dir()).expect("out dir");
        eprintln!(
            "compose: project {} with router {}",
            project.name, project.router
        );
        project
    }

    fn deploy_dir(&self) -> PathBuf {
        self.dir.path().join("deploy")
    }

    fn out_dir(&self) -> PathBuf {
        self.dir.path().join("out")
    }

    /// The deploying user, `uid:gid`: the owner of what `scenario deploy`
    /// wrote.
    fn owner(&self) -> String {
        use std::os::unix::fs::MetadataExt;
        let m = std::fs::metadata(self.deploy_dir().join("ward.json")).expect("ward.json");
        format!("{}:{}", m.uid(), m.gid())
    }

    fn log(&self) -> PathBuf {
        self.out_dir().join("allocations.jsonl")
    }

    fn compose_command(&self, args: &[&str]) -> Command {
        let mut c = Command::new("docker-compose");
        c.current_dir(root())
            .env("AUCMDP_OUT", self.out_dir())
            .env("AUCMDP_ROUTER", &self.router)
            // The auctioneer says when each patient registered.
            .env("RUST_LOG", "info")
            .args(["--no-ansi", "--project-name", &self.name, "-f"])
            .arg(root().join("docker-compose.yml"));
        for file in &self.files {
            c.arg("-f").arg(file);
        }
        c.arg("-f").arg(self.deploy_dir().join("compose.yml"));
        for file in &self.extra {
            c.arg("-f").arg(file);
        }
        c.args(args);
        c
    }

    /// Paces the auctioneer's steps (`--pace-ms`), so that a fault can be
    /// put in mid-run: a compose file of the test's own over the override,
    /// with the override's auctioneer command and the flag.
    fn pace(&mut self, ms: u64) {
        let over =
            std::fs::read_to_string(self.deploy_dir().join("compose.yml")).expect("override");
        let mut command = flat_list(&over, "auctioneer", "command");
        assert_eq!(command.first().map(String::as_str), Some("auctioneer"));
        command.push(format!("--pace-ms={ms}"));
        let mut file = "services:\n  auctioneer:\n    command:\n".to_string();
        for item in command {
            file.push_str(&format!("      - \"{item}\"\n"));
        }
        let path = self.dir.path().join("pace.yml");
        std::fs::write(&path, file).expect("write pace.yml");
        self.extra.push(path);
    }

    /// The log's records, each line parsed.
    fn records(&self) -> Vec<serde_json::Value> {
        std::fs::read_to_string(self.log())
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    }

    /// The log's records of `event` (about `patient` if given).
    fn events(&self, event: &str, patient: Option<u32>) -> usize {
        self.records()
            .iter()
            .filter(|r| r["event"] == event)
            .filter(|r| patient.is_none_or(|p| r["patient"] == p))
            .count()
    }

    /// Waits until the log holds `steps` steps, for at most `limit`.
    fn wait_logged(&self, steps: usize, limit: Duration) {
        let started = Instant::now();
        while self.events("allocation", None) < steps {
            assert!(
                started.elapsed() < limit,
                "the log holds {} steps after {limit:?}, not {steps}\n{}",
                self.events("allocation", None),
                self.logs("auctioneer")
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Waits until the log holds a record of `event` about `patient`.
    fn wait_event(&self, event: &str, patient: Option<u32>, limit: Duration) {
        let started = Instant::now();
        while self.events(event, patient) == 0 {
            assert!(
                started.elapsed() < limit,
                "no `{event}` record of {patient:?} in the log after {limit:?}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// The run's end, as logged: every step once (the log parses, with
    /// the parser the auctioneer and replay use), finished and complete.
    fn assert_finished(&self) -> auctioneer::journal::Journal {
        let text = std::fs::read_to_string(self.log()).expect("the log");
        let journal = auctioneer::journal::Journal::parse(&text)
            .unwrap_or_else(|e| panic!("the log does not parse: {e}\n{text}"));
        let finish = journal.finish.clone().expect("a finish record");
        assert!(finish.complete, "the run did not complete: {finish:?}");
        assert_eq!(finish.steps, journal.logged(), "every step logged once");
        journal
    }

    fn compose(&self, args: &[&str]) -> Output {
        run(&mut self.compose_command(args))
    }

    fn compose_ok(&self, args: &[&str]) -> String {
        let out = self.compose(args);
        assert!(
            out.status.success(),
            "docker-compose {args:?}: {:?}\n{}",
            out.status,
            text(&out.stderr)
        );
        text(&out.stdout)
    }

    /// Starts every service (the arrival gates hold the later patients'
    /// containers back: `up -d` returns once the last of them started).
    fn up(&self) -> Duration {
        let started = Instant::now();
        self.compose_ok(&["up", "-d", "--no-build"]);
        started.elapsed()
    }

    /// The id of the container of `service`.
    fn id(&self, service: &str) -> String {
        let id = self.compose_ok(&["ps", "-q", service]).trim().to_string();
        assert!(!id.is_empty(), "no container of {service}");
        id
    }

    fn inspect(&self, service: &str) -> serde_json::Value {
        let out = docker_ok(&["inspect", &self.id(service)]);
        let v: serde_json::Value = serde_json::from_str(&out).expect("docker inspect's JSON");
        v[0].clone()
    }

    fn state(&self, service: &str) -> State {
        let s = &self.inspect(service);
        State {
            status: s["State"]["Status"].as_str().unwrap_or("").to_string(),
            exit_code: s["State"]["ExitCode"].as_i64().unwrap_or(-1),
            restarts: s["RestartCount"].as_u64().unwrap_or(0),
        }
    }

    /// Whether `service`'s container has already exited 0 (its part of
    /// the run is over); panics if it exited otherwise.
    fn assert_running_or_done(&self, service: &str) -> bool {
        let s = self.state(service);
        if s.status == "exited" {
            assert_eq!(s.exit_code, 0, "{service}: {s:?}\n{}", self.logs(service));
            return true;
        }
        false
    }

    /// Waits until `service`'s container has exited for good (not
    /// restarting), for at most `limit`; its last state.
    fn wait_exited(&self, service: &str, limit: Duration) -> State {
        let started = Instant::now();
        loop {
            let s = self.state(service);
            if s.status == "exited" {
                return s;
            }
            assert!(
                started.elapsed() < limit,
                "{service} still {s:?} after {limit:?}"
            );
            std::thread::sleep(Duration::from_millis(500));
        }
    }

    /// Waits for the run's end: the auctioneer exits 0, then every patient
    /// exits 0, each without a restart.
    fn wait_run(&self, patients: u32) {
        let s = self.wait_exited("auctioneer", Duration::from_secs(600));
        assert_eq!(
            (s.exit_code, s.restarts),
            (0, 0),
            "the auctioneer: {s:?}\n{}",
            self.logs("auctioneer")
        );
        for p in 0..patients {
            let service = format!("patient-{p}");
            let s = self.wait_exited(&service, Duration::from_secs(60));
            assert_eq!(
                (s.exit_code, s.restarts),
                (0, 0),
                "{service}: {s:?}\n{}",
                self.logs(&service)
            );
        }
    }

    fn logs(&self, service: &str) -> String {
        let out = self.compose(&["logs", "--no-color", service]);
        text(&out.stdout) + &text(&out.stderr)
    }

    /// `scenario replay` of the run's log against its deployment.
    fn replay(&self) -> String {
        scenario_ok(&[
            "replay",
            &self.log().display().to_string(),
            "--deploy",
            &self.deploy_dir().display().to_string(),
            "--json",
        ])
    }

    /// The compose network's name.
    fn network(&self) -> String {
        let s = self.inspect("router");
        let networks = s["NetworkSettings"]["Networks"]
            .as_object()
            .expect("the router's networks");
        assert_eq!(networks.len(), 1, "{networks:?}");
        networks.keys().next().cloned().expect("one network")
    }
}

impl Drop for Project {
    fn drop(&mut self) {
        if std::thread::panicking() {
            let out = self.compose(&["logs", "--no-color", "--tail", "40"]);
            eprintln!("compose: the project's last logs:\n{}", text(&out.stdout));
        }
        let out = self.compose(&["down", "--volumes", "--remove-orphans", "--timeout", "3"]);
        if !out.status.success() {
            eprintln!("compose: down failed: {}", text(&out.stderr));
        }
    }
}

/// A flat list (`command:`, `volumes:`) of one service of a compose file
/// `scenario deploy` wrote: `    KEY:` then `      - item` lines.
fn flat_list(compose: &str, service: &str, key: &str) -> Vec<String> {
    let mut lines = compose
        .lines()
        .skip_while(|l| *l != format!("  {service}:"))
        .skip(1);
    let mut out = Vec::new();
    let mut inside = false;
    for line in lines.by_ref() {
        if !line.starts_with("    ") {
            break;
        }
        if line.trim() == format!("{key}:") {
            inside = true;
        } else if inside {
            match line.strip_prefix("      - ") {
                Some(item) => out.push(item.trim_matches('"').to_string()),
                None => inside = false,
            }
        }
    }
    out
}

fn simulate(scenario_file: &str) -> String {
    scenario_ok(&[
        "simulate",
        scenario_file,
        "--patients",
        "10",
        "--mechanism",
        "regret-iterative",
        "--draw",
        "0",
        "--trial",
        "0",
        "--json",
    ])
}

/// Each container's bind mounts, as `(source, destination, writable)`.
fn mounts(c: &serde_json::Value) -> Vec<(String, String, bool)> {
    let mut v: Vec<(String, String, bool)> = c["Mounts"]
        .as_array()
        .expect("Mounts")
        .iter()
        .map(|m| {
            (
                m["Source"].as_str().unwrap_or("").to_string(),
                m["Destination"].as_str().unwrap_or("").to_string(),
                m["RW"].as_bool().unwrap_or(true),
            )
        })
        .collect();
    v.sort_by(|a, b| a.1.cmp(&b.1));
    v
}

/// Read-only root, no capability, no privilege to gain, as `user` (the
/// deployer, `uid:gid`).
fn assert_hardened(service: &str, c: &serde_json::Value, user: &str) {
    let host = &c["HostConfig"];
    assert_eq!(host["ReadonlyRootfs"], true, "{service}: read-only root");
    assert_eq!(
        host["CapDrop"],
        serde_json::json!(["ALL"]),
        "{service}: cap_drop"
    );
    assert!(
        host["CapAdd"].is_null() || host["CapAdd"] == serde_json::json!([]),
        "{service}: cap_add {}",
        host["CapAdd"]
    );
    assert_eq!(host["Privileged"], false, "{service}");
    let opts: Vec<&str> = host["SecurityOpt"]
        .as_array()
        .map(|a| a.iter().filter_map(|o| o.as_str()).collect())
        .unwrap_or_default();
    assert!(
        opts.iter().any(|o| o.starts_with("no-new-privileges")),
        "{service}: security_opt {opts:?}"
    );
    assert_eq!(c["Config"]["User"], user, "{service}: runs as the deployer");
}

/// The probe: the project's image on the compose network, as `user`,
/// trying a zenoh session with the router as a client with `config`
/// (mounted), for at most a few seconds. Whether the session opened (the
/// line `scenario router` prints once it is open), and what it printed.
fn probe_session(network: &str, user: &str, config: &Path) -> (bool, String) {
    probe_session_at(network, user, config, "tcp/router:7447", &[])
}

/// [`probe_session`] to `endpoint`, with `files` also mounted, each at its
/// own path (a TLS configuration names the run's authority by its path).
fn probe_session_at(
    network: &str,
    user: &str,
    config: &Path,
    endpoint: &str,
    files: &[&Path],
) -> (bool, String) {
    let mount = format!("{}:/probe.json5:ro", config.display());
    let mut volumes = vec!["--volume".to_string(), mount];
    for f in files {
        volumes.push("--volume".to_string());
        volumes.push(format!("{}:{}:ro", f.display(), f.display()));
    }
    let volumes: Vec<&str> = volumes.iter().map(String::as_str).collect();
    let out = docker(
        &[
            &["run"][..],
            &volumes,
            &[
                "--rm",
                "--network",
                network,
                "--user",
                user,
                "--read-only",
                "--cap-drop",
                "ALL",
                "--env",
                "RUST_LOG=info",
                "--entrypoint",
                "timeout",
                IMAGE,
                "8",
                "scenario",
                "router",
                "--zenoh-config",
                "/probe.json5",
                "--mode",
                "client",
                "--connect",
                endpoint,
                "--connect-timeout-ms",
                "4000",
            ],
        ]
        .concat(),
    );
    let said = text(&out.stdout) + &text(&out.stderr);
    (said.contains(" listening on "), said)
}

/// `docker-compose up`
/// runs the demo's trial to the end in 13 containers (the router, the
/// auctioneer, 10 patients), and the log's replay is `scenario simulate`
/// byte for byte. Every container trusts no one: each agent container
/// mounts its own card and credentials and nothing else, read-only; the
/// auctioneer the ward, its credentials and its log's directory; the
/// router its configuration and users; every one has a read-only root,
/// no capabilities, no-new-privileges and runs as the deployer; only the
/// router publishes a port, on the loopback; a container on the compose
/// network without credentials gets no zenoh session (one with the
/// observer's does).
#[test]
#[ignore = "starts real containers: .ci/compose runs it (cargo test -p tests compose:: -- --ignored)"]
fn compose_up_runs_the_demo_as_simulate_does_in_containers_that_trust_no_one() {
    let demo = "scenarios/demo.toml";
    let project = Project::deploy("demo", demo);
    let up = project.up();
    eprintln!("compose: up -d took {up:?}");
    let started = Instant::now();
    project.wait_run(10);
    eprintln!("compose: the run took {:?} after up", started.elapsed());
    assert_eq!(project.replay(), simulate(demo), "replay vs simulate");

    let dep = project.deploy_dir().canonicalize().expect("deploy dir");
    let d = |name: &str| dep.join(name).display().to_string();
    for p in 0..10 {
        let service = format!("patient-{p}");
        let c = project.inspect(&service);
        assert_hardened(&service, &c, &project.owner());
        assert_eq!(
            mounts(&c),
            [
                (
                    d(&format!("patient-{p}.json")),
                    "/card/patient.json".to_string(),
                    false
                ),
                (
                    d(&format!("zenoh/patient-{p}.json5")),
                    "/zenoh/patient.json5".to_string(),
                    false
                ),
            ],
            "{service} mounts its own card and credentials only"
        );
        assert!(
            c["HostConfig"]["PortBindings"]
                .as_object()
                .is_none_or(|m| m.is_empty()),
            "{service} publishes no port"
        );
    }
    let auctioneer = project.inspect("auctioneer");
    assert_hardened("auctioneer", &auctioneer, &project.owner());
    let out = project.out_dir().canonicalize().expect("out dir");
    assert_eq!(
        mounts(&auctioneer),
        [
            (out.display().to_string(), "/data".to_string(), true),
            (d("ward.json"), "/ward/ward.json".to_string(), false),
            (
                d("zenoh/auctioneer.json5"),
                "/zenoh/auctioneer.json5".to_string(),
                false
            ),
        ],
        "the auctioneer: its log's directory, the ward and its own credentials"
    );
    let router = project.inspect("router");
    assert_hardened("router", &router, &project.owner());
    assert_eq!(
        mounts(&router),
        [
            (
                d("router.json5"),
                "/etc/zenoh/router.json5".to_string(),
                false
            ),
            (d("users.txt"), d("users.txt"), false),
        ]
    );
    assert_eq!(
        router["HostConfig"]["PortBindings"],
        serde_json::json!({"7447/tcp": [{"HostIp": "127.0.0.1", "HostPort": "7447"}]}),
        "the router's port on the loopback only"
    );
    // The router still runs (restart: unless-stopped): look inside it.
    assert_eq!(router["State"]["Status"], "running");
    // Every process in it, its init and the router alike.
    let status = docker_ok(&[
        "exec",
        &project.id("router"),
        "sh",
        "-c",
        "grep -H -E '^(CapPrm|CapEff|CapBnd|NoNewPrivs):' /proc/[0-9]*/status",
    ]);
    let lines: Vec<&str> = status.lines().collect();
    assert!(lines.len() >= 8, "two processes at least: {status}");
    for line in lines {
        let value = line.rsplit(['\t', ' ']).next().unwrap_or("");
        if line.contains("NoNewPrivs:") {
            assert_eq!(value, "1", "{line}");
        } else {
            assert_eq!(value, "0000000000000000", "no capability inside: {line}");
        }
    }
    let write = docker(&["exec", &project.id("router"), "touch", "/etc/written"]);
    assert!(
        !write.status.success() && text(&write.stderr).contains("Read-only file system"),
        "the router's root is read-only: {:?} {}",
        write.status,
        text(&write.stderr)
    );

    // The image's own user is not root.
    let image = docker_ok(&["image", "inspect", "--format", "{{.Config.User}}", IMAGE]);
    assert_eq!(image.trim(), "10001:10001");
    let id = docker_ok(&["run", "--rm", "--entrypoint", "id", IMAGE, "-u"]);
    assert_eq!(id.trim(), "10001");

    // No credentials, no session; the observer's credentials, a session.
    let network = project.network();
    let nobody = project.dir.path().join("nobody.json5");
    std::fs::write(
        &nobody,
        "{\"scouting\": {\"multicast\": {\"enabled\": false}}}\n",
    )
    .expect("write");
    let (opened, said) = probe_session(&network, &project.owner(), &nobody);
    assert!(
        !opened,
        "a client without credentials got a session: {said}"
    );
    let (opened, said) = probe_session(
        &network,
        &project.owner(),
        &dep.join("zenoh/observer.json5"),
    );
    assert!(opened, "the observer got no session: {said}");
}

/// Setup (j), whose patients
/// arrive over time, run by `docker-compose up`. A patient arriving at
/// step `a > 1` has its container held by the arrival gate `arrival-<a>`
/// until the log holds `a - 1` steps, so that it starts, and registers,
/// in the middle of the run (the auctioneer's log says so) as `scenario
/// launch` starts it; the gate has no network and sees only the log. The
/// replay is `scenario simulate`, byte for byte.
#[test]
#[ignore = "starts real containers: .ci/compose runs it (cargo test -p tests compose:: -- --ignored)"]
fn compose_up_runs_setup_j_with_patients_walking_in() {
    let file = "scenarios/setup-j.toml";
    let project = Project::deploy("setup-j", file);
    let ward: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(project.deploy_dir().join("ward.json")).expect("ward"),
    )
    .expect("ward json");
    let arrivals: Vec<u64> = ward["arrivals"]
        .as_array()
        .expect("arrivals")
        .iter()
        .map(|a| a.as_u64().expect("step"))
        .collect();
    let late: Vec<(u32, u64)> = (0..10u32)
        .map(|p| (p, arrivals[p as usize]))
        .filter(|&(_, a)| a > 1)
        .collect();
    assert!(
        late.len() >= 3,
        "setup-j's draw 0 has later patients: {arrivals:?}"
    );
    let up = project.up();
    eprintln!("compose: up -d took {up:?}; arrivals {arrivals:?}");
    project.wait_run(10);
    assert_eq!(project.replay(), simulate(file), "replay vs simulate");

    let auctioneer_logs = project.logs("auctioneer");
    for (p, a) in late {
        let gate = project.inspect(&format!("arrival-{a}"));
        assert_eq!(gate["HostConfig"]["NetworkMode"], "none", "arrival-{a}");
        assert_hardened(&format!("arrival-{a}"), &gate, &project.owner());
        assert_eq!(
            mounts(&gate),
            [(
                project
                    .out_dir()
                    .canonicalize()
                    .expect("out")
                    .display()
                    .to_string(),
                "/log".to_string(),
                false
            )]
        );
        assert_eq!(gate["State"]["ExitCode"], 0, "arrival-{a}");
        let opened = gate["State"]["FinishedAt"].as_str().expect("finished");
        let patient = project.inspect(&format!("patient-{p}"));
        let started = patient["State"]["StartedAt"].as_str().expect("started");
        // RFC 3339 with nanoseconds, in UTC: comparable as text.
        assert!(
            started > opened,
            "patient {p} (arrival {a}) started at {started}, before its gate opened at {opened}"
        );
        // The registration's history: the steps logged when it registered.
        let line = format!("registered patient {p} (");
        let logged: u64 = auctioneer_logs
            .lines()
            .find_map(|l| l.split_once(&line).map(|(_, rest)| rest))
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no `{line}` in the auctioneer's log:\n{auctioneer_logs}"));
        assert!(
            logged + 1 >= a && logged <= a,
            "patient {p} (arrives at {a}) registered with {logged} steps logged"
        );
    }
}

/// Hosts apart (docker-compose.hosts.yml over a deployment made with
/// `--tls --second-router 5`): patients 0 to 4 and the auctioneer on
/// `ward-a` with the first router, patients 5 to 9 on `ward-b` with the
/// second, and the two routers alone on `backbone`, joined over TLS. The
/// run across both is `scenario simulate`, byte for byte. Each patient is
/// on its own router's network only; the second router mounts its own
/// configuration, a dictionary of its patients alone and its own
/// certificate, never the first router's key nor the run's dictionary; it
/// admits its own patients and no one else (patient 0's credentials get
/// no session there), and from ward-b the first router cannot be reached.
#[test]
#[ignore = "starts real containers: .ci/compose runs it (cargo test -p tests compose:: -- --ignored)"]
fn compose_hosts_apart_two_routers_joined_over_tls_run_as_simulate() {
    let demo = "scenarios/demo.toml";
    let mut project = Project::deploy_with("hosts", demo, &["--tls", "--second-router", "5"]);
    project.files.push(root().join("docker-compose.hosts.yml"));
    let up = project.up();
    let started = Instant::now();
    project.wait_run(10);
    eprintln!(
        "compose: hosts apart: up -d took {up:?}, the run {:?} after it",
        started.elapsed()
    );
    let journal = project.assert_finished();
    let silent: usize = journal.steps.iter().map(|s| s.silent.len()).sum();
    assert_eq!(silent, 0, "a patient was silent across the routers");
    assert_eq!(project.replay(), simulate(demo), "replay vs simulate");

    let prefix = format!("{}_", project.name.replace('-', ""));
    let networks = |service: &str| -> Vec<String> {
        let c = project.inspect(service);
        let mut v: Vec<String> = c["NetworkSettings"]["Networks"]
            .as_object()
            .expect("networks")
            .keys()
            .map(|k| {
                k.strip_prefix(&prefix)
                    .or_else(|| k.strip_prefix(&format!("{}_", project.name)))
                    .unwrap_or(k)
                    .to_string()
            })
            .collect();
        v.sort();
        v
    };
    assert_eq!(networks("router"), ["backbone", "ward-a"]);
    assert_eq!(networks("router-b"), ["backbone", "ward-b"]);
    assert_eq!(networks("auctioneer"), ["ward-a"]);
    for p in 0..10 {
        let ward = if p < 5 { "ward-a" } else { "ward-b" };
        assert_eq!(networks(&format!("patient-{p}")), [ward], "patient-{p}");
    }

    let dep = project.deploy_dir().canonicalize().expect("deploy dir");
    let d = |name: &str| dep.join(name).display().to_string();
    let second = project.inspect("router-b");
    assert_hardened("router-b", &second, &project.owner());
    assert_eq!(
        mounts(&second),
        [
            (
                d("router-b.json5"),
                "/etc/zenoh/router.json5".to_string(),
                false
            ),
            (d("tls/ca.pem"), d("tls/ca.pem"), false),
            (d("tls/router-b-key.pem"), d("tls/router-b-key.pem"), false),
            (d("tls/router-b.pem"), d("tls/router-b.pem"), false),
            (d("users-b.txt"), d("users-b.txt"), false),
        ],
        "the second router: its own configuration, dictionary and certificate"
    );
    assert!(
        second["HostConfig"]["PortBindings"]
            .as_object()
            .is_none_or(|m| m.is_empty()),
        "the second router publishes no port"
    );
    let users_b = std::fs::read_to_string(dep.join("users-b.txt")).expect("users-b");
    let names: Vec<&str> = users_b
        .lines()
        .filter_map(|l| l.split(':').next())
        .collect();
    assert_eq!(
        names,
        [
            "patient-5",
            "patient-6",
            "patient-7",
            "patient-8",
            "patient-9"
        ]
    );

    // Who gets a session at the second router, and who reaches the first
    // from ward-b.
    let ward_b = format!("{prefix}ward-b");
    let ward_b = if docker(&["network", "inspect", &ward_b]).status.success() {
        ward_b
    } else {
        format!("{}_ward-b", project.name)
    };
    let ca = dep.join("tls/ca.pem");
    let probe = |user: &str, endpoint: &str| {
        probe_session_at(
            &ward_b,
            &project.owner(),
            &dep.join(format!("zenoh/{user}.json5")),
            endpoint,
            &[&ca],
        )
    };
    let (opened, said) = probe("patient-5", "tls/router-b:7447");
    assert!(opened, "patient 5 got no session at router-b: {said}");
    let (opened, said) = probe("patient-0", "tls/router-b:7447");
    assert!(!opened, "router-b admitted patient 0: {said}");
    let (opened, said) = probe("observer", "tls/router-b:7447");
    assert!(!opened, "router-b admitted the observer: {said}");
    let (opened, said) = probe("patient-5", "tls/router:7447");
    assert!(!opened, "the first router was reached from ward-b: {said}");
}

/// The demo's trial, paced (600 ms a step, some 11 s in all) so that a
/// fault lands mid-run: the project, started, with 4 steps logged.
fn paced_demo(name: &str) -> Project {
    let mut project = Project::deploy(name, "scenarios/demo.toml");
    project.pace(600);
    project.up();
    project.wait_logged(4, Duration::from_secs(120));
    project
}

/// A patient's container
/// killed (`docker kill`, SIGKILL to the whole container) and started
/// again mid-run, within a round deadline. The step under way waits for
/// the patient, the new agent registers again, catches up from the
/// registration's history, hears the open round again and is back; the
/// run completes, every container ends with 0, and the log's replay is
/// `scenario simulate`'s, byte for byte: the fault cost nobody anything.
#[test]
#[ignore = "starts real containers: .ci/compose runs it (cargo test -p tests compose:: -- --ignored)"]
fn compose_a_patient_container_killed_and_started_again_rejoins() {
    let project = paced_demo("kill-patient");
    let id = project.id("patient-3");
    let fault = Instant::now();
    docker_ok(&["kill", &id]);
    project.wait_event("absent", Some(3), Duration::from_secs(30));
    docker_ok(&["start", &id]);
    let started = fault.elapsed();
    project.wait_event("back", Some(3), Duration::from_secs(60));
    eprintln!(
        "compose: patient-3 killed, started {:.1} s later, back {:.1} s after the kill",
        started.as_secs_f64(),
        fault.elapsed().as_secs_f64()
    );
    project.wait_run(10);
    let journal = project.assert_finished();
    assert!(journal.departed().is_empty(), "{:?}", journal.departed());
    assert_eq!(
        project.replay(),
        simulate("scenarios/demo.toml"),
        "replay vs simulate"
    );
    eprintln!("compose: patient-3 killed and started again: equal to simulate");
}

/// The auctioneer's container killed and started again mid-run.
/// It resumes from its log (a `resume` record), every patient registers
/// again within the grace period, and no step is decided twice: the run
/// completes, and its replay is `scenario simulate`'s, byte for byte (no
/// patient missed a round).
#[test]
#[ignore = "starts real containers: .ci/compose runs it (cargo test -p tests compose:: -- --ignored)"]
fn compose_the_auctioneer_container_killed_and_started_again_resumes() {
    let project = paced_demo("kill-auctioneer");
    let id = project.id("auctioneer");
    let fault = Instant::now();
    docker_ok(&["kill", &id]);
    std::thread::sleep(Duration::from_secs(2));
    docker_ok(&["start", &id]);
    project.wait_event("resume", None, Duration::from_secs(60));
    eprintln!(
        "compose: the auctioneer killed, started 2 s later, resumed {:.1} s after the kill",
        fault.elapsed().as_secs_f64()
    );
    let s = project.wait_exited("auctioneer", Duration::from_secs(300));
    assert_eq!(s.exit_code, 0, "{s:?}\n{}", project.logs("auctioneer"));
    for p in 0..10 {
        let s = project.wait_exited(&format!("patient-{p}"), Duration::from_secs(60));
        assert_eq!((s.exit_code, s.restarts), (0, 0), "patient-{p}: {s:?}");
    }
    let journal = project.assert_finished();
    assert_eq!(journal.resumes, 1);
    assert!(journal.departed().is_empty(), "{:?}", journal.departed());
    assert_eq!(
        project.replay(),
        simulate("scenarios/demo.toml"),
        "replay vs simulate"
    );
}

/// The router's container killed and started again mid-run, 2 s
/// later. Every link drops: every token goes, the auctioneer's deadlines
/// stand still while it has no router, zenoh's clients reconnect to the
/// restarted router by themselves, and the patients are back and hear the
/// open round again; no patient is out, the run completes, and the log's
/// replay is `scenario simulate`'s, byte for byte.
#[test]
#[ignore = "starts real containers: .ci/compose runs it (cargo test -p tests compose:: -- --ignored)"]
fn compose_the_router_container_killed_and_started_again_costs_no_patient() {
    let project = paced_demo("kill-router");
    let id = project.id("router");
    let fault = Instant::now();
    docker_ok(&["kill", &id]);
    std::thread::sleep(Duration::from_secs(2));
    docker_ok(&["start", &id]);
    project.wait_event("back", None, Duration::from_secs(60));
    eprintln!(
        "compose: the router killed, started 2 s later, a patient back {:.1} s after the kill",
        fault.elapsed().as_secs_f64()
    );
    project.wait_run(10);
    let journal = project.assert_finished();
    assert!(journal.departed().is_empty(), "{:?}", journal.departed());
    assert!(
        project.events("absent", None) > 0 && project.events("back", None) > 0,
        "the outage is in the log: {} absent, {} back",
        project.events("absent", None),
        project.events("back", None)
    );
    assert_eq!(
        project.replay(),
        simulate("scenarios/demo.toml"),
        "replay vs simulate"
    );
    eprintln!("compose: the router killed and started again: equal to simulate");
}

/// A patient's container paused (`docker pause`, the cgroup
/// frozen) past zenoh's link lease (10 s), then unpaused. Its rounds wait
/// for it until their deadline and take it as silent; once the lease ends
/// the router drops its link and it is absent; thawed, its session
/// reconnects, it registers again and catches up, and is back. The run
/// completes, and `scenario replay` recomputes it from the log.
#[test]
#[ignore = "starts real containers: .ci/compose runs it (cargo test -p tests compose:: -- --ignored)"]
fn compose_a_patient_container_paused_past_the_link_lease_comes_back() {
    let project = paced_demo("pause-patient");
    let id = project.id("patient-3");
    let fault = Instant::now();
    docker_ok(&["pause", &id]);
    project.wait_event("absent", Some(3), Duration::from_secs(60));
    let absent = fault.elapsed();
    std::thread::sleep(Duration::from_secs(1));
    docker_ok(&["unpause", &id]);
    let thawed = Instant::now();
    project.wait_event("back", Some(3), Duration::from_secs(60));
    eprintln!(
        "compose: patient-3 paused, absent {:.1} s later (the lease), unpaused, back {:.1} s after the unpause",
        absent.as_secs_f64(),
        thawed.elapsed().as_secs_f64()
    );
    project.wait_run(10);
    let journal = project.assert_finished();
    assert!(journal.departed().is_empty(), "{:?}", journal.departed());
    project.replay();
}

/// `service`'s container taken off the compose network (`docker network
/// disconnect`) for `secs` once 4 steps are logged, then put back on it
/// (`docker network connect`, the same address): the run completes, every
/// container ends with 0, and the log's replay is what `scenario replay`
/// recomputes; `equal` says it must also be `scenario simulate`'s (a
/// disconnection shorter than the 10 s round deadline, which TCP and every
/// wait outlast). Returns whether it was.
fn disconnected(name: &str, service: &str, secs: u64, equal: bool) -> bool {
    let project = paced_demo(name);
    let network = project.network();
    let id = project.id(service);
    let address = || {
        project.inspect(service)["NetworkSettings"]["Networks"][&network]["IPAddress"]
            .as_str()
            .unwrap_or("")
            .to_string()
    };
    let ip = address();
    let fault = Instant::now();
    docker_ok(&["network", "disconnect", &network, &id]);
    std::thread::sleep(Duration::from_secs(secs));
    let mut connect = vec!["network", "connect"];
    // The same address where the engine allows choosing it: a link that
    // comes back on another address is a dead link until the lease ends.
    let same_ip = !ip.is_empty()
        && docker(&["network", "connect", "--ip", &ip, &network, &id])
            .status
            .success();
    if !same_ip {
        connect.extend([network.as_str(), id.as_str()]);
        docker_ok(&connect);
    }
    let back = address();
    project.wait_run(10);
    let journal = project.assert_finished();
    assert!(journal.departed().is_empty(), "{:?}", journal.departed());
    let replayed = project.replay();
    let is_simulate = replayed == simulate("scenarios/demo.toml");
    let silent: usize = journal.steps.iter().map(|s| s.silent.len()).sum();
    eprintln!(
        "compose: {service} off the network for {secs} s (address {ip}, back on {back}): \
         run over {:.1} s after the fault, {silent} silent, {} absent, {} back: {}",
        fault.elapsed().as_secs_f64(),
        project.events("absent", None),
        project.events("back", None),
        if is_simulate {
            "equal to simulate"
        } else {
            "equal to replay, not to simulate"
        }
    );
    if equal {
        assert!(is_simulate, "replay vs simulate:\n{replayed}");
    }
    is_simulate
}

/// A patient's container off the network for 3 s: within the round
/// deadline and zenoh's lease, nothing is lost.
#[test]
#[ignore = "starts real containers: .ci/compose runs it (cargo test -p tests compose:: -- --ignored)"]
fn compose_a_patient_off_the_network_for_3_s_changes_nothing() {
    disconnected("net-patient-3s", "patient-3", 3, true);
}

/// A patient's container off the network for 12 s, past the lease: its
/// rounds give up on it, its token goes, and it is back once connected.
#[test]
#[ignore = "starts real containers: .ci/compose runs it (cargo test -p tests compose:: -- --ignored)"]
fn compose_a_patient_off_the_network_for_12_s_comes_back() {
    disconnected("net-patient-12s", "patient-3", 12, false);
}

/// The auctioneer's container off the network for 3 s: nothing is lost.
#[test]
#[ignore = "starts real containers: .ci/compose runs it (cargo test -p tests compose:: -- --ignored)"]
fn compose_the_auctioneer_off_the_network_for_3_s_changes_nothing() {
    disconnected("net-auctioneer-3s", "auctioneer", 3, true);
}

/// The auctioneer's container off the network for 12 s, past the lease:
/// the rounds under way give up on the patients before the auctioneer
/// learns it has no router; then its clock stands still until it is back.
#[test]
#[ignore = "starts real containers: .ci/compose runs it (cargo test -p tests compose:: -- --ignored)"]
fn compose_the_auctioneer_off_the_network_for_12_s_comes_back() {
    disconnected("net-auctioneer-12s", "auctioneer", 12, false);
}

/// A rolling restart during one run: every service's container, the
/// router, the auctioneer and each patient still running, killed and
/// started again (`docker restart --time 0`) one after another, each once
/// the one before is back. Every restart is shorter than a round
/// deadline: the run completes, and its replay is `scenario simulate`'s.
#[test]
#[ignore = "starts real containers: .ci/compose runs it (cargo test -p tests compose:: -- --ignored)"]
fn compose_a_rolling_restart_of_every_service_changes_nothing() {
    let mut project = Project::deploy("rolling", "scenarios/demo.toml");
    // Slow enough for twelve restarts within the run.
    project.pace(1500);
    project.up();
    project.wait_logged(2, Duration::from_secs(120));
    let started = Instant::now();
    let mut restarted = Vec::new();
    let services: Vec<String> = ["router", "auctioneer"]
        .iter()
        .map(|s| s.to_string())
        .chain((0..10).map(|p| format!("patient-{p}")))
        .collect();
    for service in &services {
        // Once the run is over, a container restarted may come back after
        // the auctioneer has left, with nobody to tell it of the finish:
        // the restart is of a run, not of what follows it.
        if project.events("finish", None) > 0 {
            break;
        }
        if project.assert_running_or_done(service) {
            continue;
        }
        let before = project.events("allocation", None);
        docker_ok(&["restart", "--time", "0", &project.id(service)]);
        restarted.push(service.clone());
        // Back: the run moves on by a step (or has finished).
        let limit = Instant::now() + Duration::from_secs(60);
        while project.events("allocation", None) <= before && project.events("finish", None) == 0 {
            assert!(
                Instant::now() < limit,
                "the run did not move on after {service}'s restart"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    eprintln!(
        "compose: a rolling restart of {} services ({}) over {:.1} s",
        restarted.len(),
        restarted.join(", "),
        started.elapsed().as_secs_f64()
    );
    assert!(
        restarted.len() >= 4,
        "the run ended before the restart went round: {restarted:?}"
    );
    project.wait_run(10);
    let journal = project.assert_finished();
    assert!(journal.departed().is_empty(), "{:?}", journal.departed());
    assert_eq!(
        project.replay(),
        simulate("scenarios/demo.toml"),
        "replay vs simulate"
    );
    eprintln!("compose: the rolling restart: equal to simulate");
}

/// The override's arrival gates and hardening, as text (no engine needed:
/// this one runs in the ordinary test run). On setup (j), each patient
/// arriving at step `a > 1` waits for the gate `arrival-<a>`, which waits
/// for `a - 1` logged steps; patients arriving at step 0 or 1 wait for no
/// gate; every service of the override runs as the deployer with a
/// read-only root, no capabilities and no-new-privileges, and a gate has
/// no network and sees the log's directory only, read-only.
#[test]
fn the_override_gates_later_patients_and_hardens_every_service() {
    let dir = tempfile::tempdir().expect("temp dir");
    let deploy = dir.path().join("deploy");
    scenario_ok(&[
        "deploy",
        "scenarios/setup-j.toml",
        "--patients",
        "10",
        "--mechanism",
        "regret-iterative",
        "--draw",
        "0",
        "--trial",
        "0",
        "--out",
        &deploy.display().to_string(),
    ]);
    let over = std::fs::read_to_string(deploy.join("compose.yml")).expect("override");
    let ward: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(deploy.join("ward.json")).expect("ward"))
            .expect("ward json");
    let arrivals: Vec<u64> = ward["arrivals"]
        .as_array()
        .expect("arrivals")
        .iter()
        .map(|a| a.as_u64().expect("step"))
        .collect();
    // Each service's block of lines.
    let mut blocks: Vec<(String, Vec<&str>)> = Vec::new();
    for line in over.lines() {
        let service = line
            .strip_prefix("  ")
            .filter(|l| !l.starts_with(' '))
            .and_then(|l| l.strip_suffix(':'));
        match service {
            Some(name) => blocks.push((name.to_string(), Vec::new())),
            None => {
                if let Some((_, lines)) = blocks.last_mut() {
                    lines.push(line);
                }
            }
        }
    }
    let block = |name: &str| -> Vec<&str> {
        blocks
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, l)| l.clone())
            .unwrap_or_else(|| panic!("no service {name} in\n{over}"))
    };
    let mut gates: Vec<u64> = arrivals.iter().copied().filter(|&a| a > 1).collect();
    gates.dedup();
    assert!(
        gates.len() >= 2,
        "setup-j's draw 0 has later arrivals: {arrivals:?}"
    );
    let expected: Vec<String> = ["router", "auctioneer"]
        .iter()
        .map(|s| s.to_string())
        .chain(gates.iter().map(|a| format!("arrival-{a}")))
        .chain((0..10).map(|p| format!("patient-{p}")))
        .collect();
    let names: Vec<String> = blocks.iter().map(|(n, _)| n.clone()).collect();
    assert_eq!(names, expected);
    for a in &gates {
        let name = format!("arrival-{a}");
        let lines = block(&name);
        assert!(lines.contains(&"    network_mode: none"), "{name}");
        assert_eq!(
            flat_list(&over, &name, "volumes"),
            ["${AUCMDP_OUT:-./out}:/log:ro"]
        );
        assert_eq!(
            flat_list(&over, &name, "command"),
            [
                "scenario".to_string(),
                "wait-step".to_string(),
                "/log/allocations.jsonl".to_string(),
                (a - 1).to_string()
            ]
        );
    }
    for (p, &a) in arrivals.iter().enumerate() {
        let name = format!("patient-{p}");
        let lines = block(&name);
        let waits: Vec<&str> = lines
            .iter()
            .filter_map(|l| l.trim().strip_prefix("arrival-"))
            .collect();
        if a > 1 {
            assert_eq!(waits, [format!("{a}:")], "{name} arrives at {a}");
        } else {
            assert!(waits.is_empty(), "{name} arrives at {a}: {waits:?}");
        }
    }
    use std::os::unix::fs::MetadataExt;
    let m = std::fs::metadata(deploy.join("ward.json")).expect("ward.json");
    let user = format!("    user: \"{}:{}\"", m.uid(), m.gid());
    for (name, lines) in &blocks {
        assert!(
            lines.contains(&user.as_str()),
            "{name} runs as the deployer"
        );
        if name == "router" || name == "auctioneer" {
            // The compose file gives them the rest.
            continue;
        }
        for needed in [
            "    read_only: true",
            "    cap_drop:",
            "      - ALL",
            "      - no-new-privileges:true",
        ] {
            assert!(lines.contains(&needed), "{name}: no `{needed}`");
        }
    }
    let compose = std::fs::read_to_string(root().join("docker-compose.yml")).expect("compose file");
    for service in ["router", "auctioneer"] {
        let lines: Vec<&str> = compose
            .lines()
            .skip_while(|l| *l != format!("  {service}:"))
            .skip(1)
            .take_while(|l| l.starts_with("    ") || l.is_empty())
            .collect();
        for needed in [
            "    read_only: true",
            "    cap_drop:",
            "      - ALL",
            "      - no-new-privileges:true",
        ] {
            assert!(
                lines.contains(&needed),
                "compose file's {service}: no `{needed}`"
            );
        }
    }
}

/// A container given a memory limit (`docker run --memory`, as compose's
/// `mem_limit` sets it) refuses a run too big for it at once, naming its
/// cgroup's limit: the machine's MemAvailable would have let it start and
/// abort mid-solve.
#[test]
#[ignore = "starts real containers: .ci/compose runs it (cargo test -p tests compose:: -- --ignored)"]
fn compose_a_memory_limited_container_refuses_a_run_naming_its_cgroup() {
    use std::os::unix::fs::PermissionsExt;
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    engine_and_image();
    let dir = tempfile::Builder::new()
        .prefix("aucmdp-compose-mem-")
        .tempdir()
        .expect("temp dir");
    // 3000 patients over 10N steps: about 18 GiB of policies.
    let file = dir.path().join("big.toml");
    std::fs::write(
        &file,
        "name = \"budget\"\npatients = 3000\nresources = 4\nconditions = 4\npathway_length = 4\nhorizon = \"10N\"\ndraws = 1\ntrials = 1\nmechanisms = [\"regret-iterative\"]\nseed = 1\n",
    )
    .expect("write the scenario");
    // The image's user reads it through a read-only mount.
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o755)).expect("chmod");
    std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o644)).expect("chmod");
    let volume = format!("{}:/in:ro", dir.path().display());
    let out = docker(&[
        "run",
        "--rm",
        "--memory",
        "256m",
        "--read-only",
        "--cap-drop",
        "ALL",
        "--security-opt",
        "no-new-privileges",
        "--network",
        "none",
        "-v",
        &volume,
        IMAGE,
        "scenario",
        "run",
        "/in/big.toml",
    ]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "exit {:?}: {err}", out.status);
    assert!(
        err.contains("fields `patients` = 3000") && err.contains("needs about"),
        "{err}"
    );
    assert!(
        err.contains("the cgroup's memory.max")
            || err.contains("the cgroup's memory.limit_in_bytes"),
        "the refusal names the container's cgroup limit: {err}"
    );
    eprintln!(
        "compose: a 256 MiB container refused the run: {}",
        err.trim()
    );
}

//! Hosts, latency and partitions on one machine. Each
//! test makes its own network namespaces, one per "host", each joined to
//! the root namespace (the hub) by a veth pair with a /30 of 10.213.X.0/24,
//! X a slot no other test holds (slot files in `/run/aucmdp-netns`, taken
//! under a lock, so that test processes running at once do not collide;
//! what a killed test process left behind is swept by the next), and
//! removes them when it ends, panic or not (`Net`'s Drop). The agents and
//! the auctioneer a launch starts are put on their hosts by wrapper scripts
//! (`AUCMDP_BIN_DIR`) that `ip netns exec` the real binaries:
//!
//! ```text
//!   ns r (router, auctioneer) ── 10.213.X.0/30 ──┐
//!   ns a (launch: collector, agents) ─ .4/30 ──── root (hub: forwarding, proxy)
//!   ns b (the partitioned agents) ──── .8/30 ────┘
//! ```
//!
//! They need root and a kernel that makes namespaces, so they are ignored
//! by a plain `cargo test` (which says so) and run with `-- --ignored`, as
//! CI does; asked to run where a namespace or a veth pair cannot be made,
//! a test fails naming why. Each one that ran prints `netns: ran <test>`,
//! and CI counts those lines. The root's FORWARD chain may drop what it
//! does not know (a Docker engine sets its policy to DROP): each test
//! admits its own hosts' traffic there, by rules it removes on its way
//! out.
//!
//! The kernel has no netem: latency, jitter and stalls come from a TCP
//! proxy in the root namespace (`proxy`), partitions from setting a veth
//! down. Every wait is generous, and nothing here measures time.

use crate::proxy::{Faults, Proxy};
use crate::support::{bin, root};
use std::fs::OpenOptions;
use std::io::Read;
use std::net::{Ipv4Addr, SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The longest any one process run may take here, on a loaded 2-core box.
const RUN_TIMEOUT: Duration = Duration::from_secs(240);

/// Where the slots are kept, across test processes.
const STATE: &str = "/run/aucmdp-netns";

/// The router's port inside its namespace.
const ROUTER_PORT: u16 = 7447;

const PATIENTS: u32 = 6;
const MECHANISM: &str = "regret-iterative";

// ---------------------------------------------------------------------------
// The namespaces.

/// `ip ARGS`, its error output on failure.
fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

fn ip_out(args: &[&str]) -> String {
    Command::new("ip")
        .args(args)
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
        .unwrap_or_default()
}

fn alive(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

/// Runs `f` holding the exclusive lock over the slots: a mutex between
/// this process's tests, and a lock file made with `create_new` between
/// test processes (a holder that died leaves it behind: taken over once
/// its pid is gone, or once it is 5 s old without one).
fn locked<T>(f: impl FnOnce() -> T) -> std::io::Result<T> {
    static LOCAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _local = LOCAL.lock().unwrap_or_else(|e| e.into_inner());
    std::fs::create_dir_all(STATE)?;
    let path = Path::new(STATE).join(".lock");
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        match OpenOptions::new().write(true).create_new(true).open(&path) {
            Ok(mut file) => {
                use std::io::Write;
                file.write_all(std::process::id().to_string().as_bytes())?;
                break;
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                let holder = std::fs::read_to_string(&path)
                    .ok()
                    .and_then(|t| t.trim().parse::<u32>().ok());
                let age = std::fs::metadata(&path)
                    .and_then(|m| m.modified())
                    .ok()
                    .and_then(|m| m.elapsed().ok())
                    .unwrap_or_default();
                let stale = match holder {
                    Some(pid) => !alive(pid),
                    None => age > Duration::from_secs(5),
                };
                if stale {
                    let _ = std::fs::remove_file(&path);
                } else if Instant::now() > deadline {
                    return Err(std::io::Error::other(format!(
                        "{} held for more than 60 s",
                        path.display()
                    )));
                } else {
                    std::thread::sleep(Duration::from_millis(5));
                }
            }
            Err(e) => return Err(e),
        }
    }
    let out = f();
    let _ = std::fs::remove_file(&path);
    Ok(out)
}

fn slot_file(octet: u8) -> PathBuf {
    Path::new(STATE).join(octet.to_string())
}

fn forward_file(octet: u8) -> PathBuf {
    Path::new(STATE).join(format!("{octet}.fwd"))
}

fn saved_forward_file() -> PathBuf {
    Path::new(STATE).join("ip_forward")
}

const IP_FORWARD: &str = "/proc/sys/net/ipv4/ip_forward";

/// The slots whose owner is alive, and which of them want forwarding.
fn live_slots() -> Vec<(u8, bool)> {
    let mut out = Vec::new();
    for octet in 0..=255u8 {
        if let Ok(text) = std::fs::read_to_string(slot_file(octet)) {
            if text.trim().parse::<u32>().is_ok_and(alive) {
                out.push((octet, forward_file(octet).exists()));
            }
        }
    }
    out
}

/// Removes what a test process that died without its Drop left behind:
/// its namespaces, root veths and routes, its slot; and the root's
/// forwarding setting if nobody wants it any more. Under the lock.
fn sweep() {
    for line in ip_out(&["netns", "list"]).lines() {
        let name = line.split_whitespace().next().unwrap_or("");
        let Some(rest) = name.strip_prefix("aucmdp-") else {
            continue;
        };
        let pid = rest.split('-').next().and_then(|p| p.parse::<u32>().ok());
        if pid.is_some_and(|p| !alive(p)) {
            let _ = ip(&["netns", "del", name]);
        }
    }
    for octet in 0..=255u8 {
        let Ok(text) = std::fs::read_to_string(slot_file(octet)) else {
            continue;
        };
        if text.trim().parse::<u32>().is_ok_and(alive) {
            continue;
        }
        release_links(octet);
        let _ = std::fs::remove_file(forward_file(octet));
        let _ = std::fs::remove_file(slot_file(octet));
    }
    if !live_slots().iter().any(|(_, f)| *f) {
        restore_forwarding();
    }
}

fn restore_forwarding() {
    if let Ok(old) = std::fs::read_to_string(saved_forward_file()) {
        let _ = std::fs::write(IP_FORWARD, old.trim());
        let _ = std::fs::remove_file(saved_forward_file());
    }
}

/// The root veths, blackhole routes and forwarding rules of a slot.
fn release_links(octet: u8) {
    for role in ["r", "a", "b"] {
        let _ = ip(&["link", "del", &veth_name(octet, role)]);
    }
    let prefix = format!("10.213.{octet}.0/24");
    let _ = ip(&["route", "flush", "root", &prefix]);
    release_forward_rules(octet);
}

/// The comment that marks a slot's rules in the root's FORWARD chain.
fn forward_rule_tag(octet: u8) -> String {
    format!("aucmdp-netns-{octet}")
}

/// `iptables -w ARGS`: `None` where there is no iptables command (the
/// rules of a firewall managed otherwise, nftables alone, are then this
/// machine's own business), its error output on failure.
fn iptables(args: &[&str]) -> Option<Result<String, String>> {
    let out = Command::new("iptables")
        .arg("-w")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .ok()?;
    Some(if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(format!(
            "iptables {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    })
}

/// Lets the root forward between this slot's hosts whatever the FORWARD
/// chain's policy: a Docker engine sets it to DROP, and would otherwise
/// cut every host off from every other.
fn admit_forwarding(octet: u8, hosts: &[(String, Host)]) {
    let subnet = format!("10.213.{octet}.0/24");
    let tag = forward_rule_tag(octet);
    for (_, host) in hosts {
        let rule = [
            "-I",
            "FORWARD",
            "1",
            "-i",
            &host.veth,
            "-d",
            &subnet,
            "-m",
            "comment",
            "--comment",
            &tag,
            "-j",
            "ACCEPT",
        ];
        if let Some(Err(e)) = iptables(&rule) {
            panic!("netns setup: {e}");
        }
    }
}

/// Deletes the FORWARD rules [`admit_forwarding`] added for a slot.
fn release_forward_rules(octet: u8) {
    let Some(Ok(listed)) = iptables(&["-S", "FORWARD"]) else {
        return;
    };
    let tag = forward_rule_tag(octet);
    for line in listed.lines() {
        let Some(rule) = line.strip_prefix("-A FORWARD ") else {
            continue;
        };
        let words: Vec<&str> = rule.split_whitespace().collect();
        if words.iter().any(|w| w.trim_matches('"') == tag) {
            let mut args = vec!["-D", "FORWARD"];
            args.extend(words.iter().map(|w| w.trim_matches('"')));
            let _ = iptables(&args);
        }
    }
}

fn veth_name(octet: u8, role: &str) -> String {
    format!("aucmdp{octet}{role}")
}

/// One host: a namespace and the veth pair joining it to the root.
#[derive(Clone, Debug)]
struct Host {
    ns: String,
    /// The root side's name.
    veth: String,
    /// The root side's address, this host's gateway.
    gateway: Ipv4Addr,
    /// The host's own address.
    addr: Ipv4Addr,
    /// The /30, for the blackhole route.
    prefix: String,
}

/// The namespaces of one test, removed on drop.
struct Net {
    octet: u8,
    hosts: Vec<(String, Host)>,
    forwarding: bool,
}

/// Why a test could not make its hosts.
struct Unavailable(String);

impl Net {
    /// One host per role (`r`, `a`, `b`), with the root forwarding between
    /// them if `forwarding`; a test asked to run where the kernel or the
    /// permissions refuse fails, saying which.
    fn new(test: &str, roles: &[&str], forwarding: bool) -> Net {
        match Net::try_new(roles, forwarding) {
            Ok(net) => net,
            Err(Unavailable(why)) => panic!(
                "netns: {test} cannot run here: {why} (these tests need root and network namespaces)"
            ),
        }
    }

    fn try_new(roles: &[&str], forwarding: bool) -> Result<Net, Unavailable> {
        // Can this process make a namespace at all?
        static PROBES: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let probe = format!(
            "aucmdp-{}-probe{}",
            std::process::id(),
            PROBES.fetch_add(1, Ordering::SeqCst)
        );
        ip(&["netns", "add", &probe]).map_err(Unavailable)?;
        let _ = ip(&["netns", "del", &probe]);
        let octet = locked(|| {
            sweep();
            let start = (std::process::id() % 256) as usize;
            (0..256).map(|i| ((start + i * 37) % 256) as u8).find(|&o| {
                let prefix = format!("10.213.{o}.0/24");
                !slot_file(o).exists()
                    && ip_out(&["-4", "-o", "addr", "show", "to", &prefix])
                        .trim()
                        .is_empty()
                    && ip_out(&["-4", "route", "show", "root", &prefix])
                        .trim()
                        .is_empty()
                    && std::fs::write(slot_file(o), std::process::id().to_string()).is_ok()
            })
        })
        .map_err(|e| Unavailable(format!("{STATE}: {e}")))?
        .ok_or_else(|| Unavailable("no free slot in 10.213.0.0/16".to_string()))?;
        let mut net = Net {
            octet,
            hosts: Vec::new(),
            forwarding: false,
        };
        for (i, role) in roles.iter().enumerate() {
            let base = (4 * i) as u8;
            let host = Host {
                ns: format!("aucmdp-{}-{octet}-{role}", std::process::id()),
                veth: veth_name(octet, role),
                gateway: Ipv4Addr::new(10, 213, octet, base + 1),
                addr: Ipv4Addr::new(10, 213, octet, base + 2),
                prefix: format!("10.213.{octet}.{base}/30"),
            };
            // The kernel's or the permissions' refusal: a skip.
            ip(&["netns", "add", &host.ns]).map_err(Unavailable)?;
            net.hosts.push((role.to_string(), host.clone()));
            ip(&[
                "link", "add", &host.veth, "type", "veth", "peer", "name", "veth0", "netns",
                &host.ns,
            ])
            .map_err(Unavailable)?;
            // Past this, a failure is this file's bug: no skip.
            let gw = format!("{}/30", host.gateway);
            let addr = format!("{}/30", host.addr);
            let gateway = host.gateway.to_string();
            for args in [
                vec!["-n", &host.ns, "link", "set", "lo", "up"],
                vec!["addr", "add", &gw, "dev", &host.veth],
                vec!["link", "set", &host.veth, "up"],
                vec!["-n", &host.ns, "addr", "add", &addr, "dev", "veth0"],
                vec!["-n", &host.ns, "link", "set", "veth0", "up"],
                vec!["-n", &host.ns, "route", "add", "default", "via", &gateway],
                // While the veth is down, the root drops what it would
                // forward to the host instead of sending it out of its
                // own default route.
                vec!["route", "add", "blackhole", &host.prefix, "metric", "4242"],
            ] {
                ip(&args).unwrap_or_else(|e| panic!("netns setup: {e}"));
            }
        }
        if forwarding {
            locked(|| {
                if !saved_forward_file().exists() {
                    let old = std::fs::read_to_string(IP_FORWARD).unwrap_or_else(|_| "0".into());
                    std::fs::write(saved_forward_file(), old.trim()).expect("save ip_forward");
                }
                std::fs::write(forward_file(octet), "").expect("forwarding marker");
                std::fs::write(IP_FORWARD, "1").expect("net.ipv4.ip_forward=1");
            })
            .expect("the slots' lock");
            net.forwarding = true;
            admit_forwarding(octet, &net.hosts);
        }
        Ok(net)
    }

    fn host(&self, role: &str) -> &Host {
        &self
            .hosts
            .iter()
            .find(|(r, _)| r == role)
            .unwrap_or_else(|| panic!("no host {role}"))
            .1
    }

    /// Sets a host's link up or down (its root side): down, nothing goes
    /// in or out of the namespace, and TCP retransmits into the void.
    fn set_link(&self, role: &str, up: bool) {
        let host = self.host(role);
        ip(&["link", "set", &host.veth, if up { "up" } else { "down" }])
            .unwrap_or_else(|e| panic!("{e}"));
        if up {
            // The host's side kept its routes (carrier down, not admin down);
            // make sure of its default route anyway.
            ip(&[
                "-n",
                &host.ns,
                "route",
                "replace",
                "default",
                "via",
                &host.gateway.to_string(),
            ])
            .unwrap_or_else(|e| panic!("{e}"));
        }
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        for (_, host) in &self.hosts {
            // Whatever this test started in its namespaces and is still
            // there (a launch's children, should the launch be killed).
            for pid in ip_out(&["netns", "pids", &host.ns]).split_whitespace() {
                let _ = Command::new("kill").args(["-KILL", pid]).status();
            }
            let _ = ip(&["link", "del", &host.veth]);
            let _ = ip(&["netns", "del", &host.ns]);
        }
        let octet = self.octet;
        let forwarding = self.forwarding;
        let _ = locked(|| {
            release_links(octet);
            let _ = std::fs::remove_file(forward_file(octet));
            let _ = std::fs::remove_file(slot_file(octet));
            if forwarding && !live_slots().iter().any(|(_, f)| *f) {
                restore_forwarding();
            }
        });
    }
}

/// `ip netns exec NS PROGRAM`: `ip` sets the namespace and execs the
/// program (same pid, so killing the child kills the program).
fn in_ns(ns: &str, program: &Path) -> Command {
    let mut c = Command::new("ip");
    c.args(["netns", "exec", ns]).arg(program);
    c
}

// ---------------------------------------------------------------------------
// Processes, deployments and the checker (copied from network.rs, which this
// file does not touch).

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

fn demo() -> String {
    root().join("scenarios/demo.toml").display().to_string()
}

fn simulate(patients: u32, mechanism: &str, draw: u32, trial: u32) -> String {
    let out = Command::new(bin("scenario"))
        .args(["simulate", &demo(), "--json", "--mechanism", mechanism])
        .args(["--patients", &patients.to_string()])
        .args(["--draw", &draw.to_string(), "--trial", &trial.to_string()])
        .output()
        .expect("simulate runs");
    assert!(out.status.success(), "simulate: {}", text(&out.stderr));
    text(&out.stdout)
}

/// A deployment (`scenario deploy --collector`) of the demo ward in a
/// temporary directory, with a run id of its own.
struct Deployed {
    dir: tempfile::TempDir,
}

impl Deployed {
    fn path(&self) -> String {
        self.dir.path().display().to_string()
    }
}

fn deploy(tag: &str) -> Deployed {
    let dir = tempfile::tempdir().expect("temp dir");
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    let run = format!("test-{tag}-{}-{nanos}", std::process::id());
    let out = Command::new(bin("scenario"))
        .args(["deploy", &demo(), "--mechanism", MECHANISM])
        .args(["--run", &run, "--collector"])
        .args(["--patients", &PATIENTS.to_string()])
        .args(["--draw", "0", "--trial", "0"])
        .arg("--out")
        .arg(dir.path())
        .output()
        .expect("deploy runs");
    assert!(out.status.success(), "deploy: {}", text(&out.stderr));
    Deployed { dir }
}

/// `scenario replay LOG --deploy DIR --json`: the document.
fn replay(log: &Path, dep: &Deployed) -> serde_json::Value {
    let out = Command::new(bin("scenario"))
        .arg("replay")
        .arg(log)
        .args(["--deploy", &dep.path(), "--json"])
        .output()
        .expect("replay runs");
    assert!(out.status.success(), "replay: {}", text(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("replay prints one JSON document")
}

fn assert_launch_is_replay(launched: &Output, log: &Path, dep: &Deployed) -> serde_json::Value {
    let doc: serde_json::Value = serde_json::from_slice(&launched.stdout).unwrap_or_else(|e| {
        panic!(
            "launch printed no document ({e}): {}",
            text(&launched.stderr)
        )
    });
    let replayed = replay(log, dep);
    assert_eq!(
        doc,
        replayed,
        "launch against replay; the launch's stderr:\n{}",
        text(&launched.stderr)
    );
    doc
}

fn journal(log: &Path) -> auctioneer::journal::Journal {
    let text = std::fs::read_to_string(log).expect("the log");
    auctioneer::journal::Journal::parse(&text).unwrap_or_else(|e| panic!("the log: {e}"))
}

fn records(log: &Path, event: &str) -> Vec<serde_json::Value> {
    std::fs::read_to_string(log)
        .expect("the log")
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["event"] == event)
        .collect()
}

/// The deployment's router (`scenario router`, enforcing its router.json5)
/// in `host`'s namespace, on its address; returns once it accepts TCP (from
/// the root namespace).
fn router(dep: &Deployed, host: &Host) -> Spawned {
    let endpoint = format!("tcp/{}:{ROUTER_PORT}", host.addr);
    let process = Spawned::new(
        "scenario router",
        in_ns(&host.ns, &bin("scenario"))
            .arg("router")
            .arg("--zenoh-config")
            .arg(dep.dir.path().join("router.json5"))
            .args(["--listen", &endpoint]),
    );
    let addr = SocketAddr::new(host.addr.into(), ROUTER_PORT);
    let deadline = Instant::now() + Duration::from_secs(60);
    while TcpStream::connect_timeout(&addr, Duration::from_millis(500)).is_err() {
        assert!(
            Instant::now() < deadline,
            "the router did not listen on {addr} within 60 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    process
}

/// `scenario launch --json` of the deployment's trial in `host`'s
/// namespace, every process a client of `endpoint`; `bin_dir` replaces
/// the directory of the `agent` and `auctioneer` binaries
/// (`AUCMDP_BIN_DIR`).
fn launch(
    host: &Host,
    dep: &Deployed,
    endpoint: &str,
    log: &Path,
    extra: &[&str],
    bin_dir: Option<&Path>,
) -> Spawned {
    let mut command = in_ns(&host.ns, &bin("scenario"));
    command
        .args(["launch", &demo(), "--json", "--mechanism", MECHANISM])
        .args(["--patients", &PATIENTS.to_string()])
        .args(["--draw", "0", "--trial", "0"])
        .args(["--deploy", &dep.path(), "--connect", endpoint])
        .arg("--log")
        .arg(log)
        .args(extra);
    if let Some(dir) = bin_dir {
        command.env("AUCMDP_BIN_DIR", dir);
    }
    Spawned::new("scenario launch", &mut command)
}

/// Waits until the log holds `steps` allocations.
fn wait_for_steps(log: &Path, steps: usize) {
    let deadline = Instant::now() + Duration::from_secs(120);
    while std::fs::read_to_string(log)
        .map(|t| t.matches("\"allocation\"").count())
        .unwrap_or(0)
        < steps
    {
        assert!(Instant::now() < deadline, "the run did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Checks the log: the run completed, nobody departed, every step once.
fn assert_complete(log: &Path) -> auctioneer::journal::Journal {
    let j = journal(log);
    let finish = j.finish.clone().expect("the log says how the run ended");
    assert!(finish.complete && finish.departed.is_empty(), "{finish:?}");
    assert_eq!(j.logged(), finish.steps, "every step logged once");
    j
}

// ---------------------------------------------------------------------------
// The tests.

/// The whole run, the auctioneer, the collector and every agent, through a
/// proxy that delays every chunk by 5 ± 2 ms (order kept) and stalls one
/// direction of every connection for 300 ms every second: the document is
/// `simulate`'s, byte for byte, and replay's. Nothing went through any
/// other way: the root does not forward, the router's host is reachable
/// from the agents' only through the proxy.
#[test]
#[ignore = "needs root and network namespaces: cargo test -p tests netns -- --ignored (CI runs them)"]
fn delay_and_stalls_change_nothing() {
    let name = "delay_and_stalls_change_nothing";
    let net = Net::new(name, &["r", "a"], false);
    let started = Instant::now();
    let (r, a) = (net.host("r").clone(), net.host("a").clone());
    let dep = deploy("netns-delay");
    let _router = router(&dep, &r);
    let proxy = Proxy::start(
        SocketAddr::new(a.gateway.into(), 0),
        SocketAddr::new(r.addr.into(), ROUTER_PORT),
        Faults {
            delay: Duration::from_millis(5),
            jitter: Duration::from_millis(2),
            stall_every: Duration::from_secs(1),
            stall_for: Duration::from_millis(300),
            seed: 11,
        },
    );
    let endpoint = format!("tcp/{}", proxy.addr);
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let expected = simulate(PATIENTS, MECHANISM, 0, 0);
    let out = launch(&a, &dep, &endpoint, &log, &[], None).wait(RUN_TIMEOUT);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout), expected, "launch against simulate");
    assert_launch_is_replay(&out, &log, &dep);
    let j = assert_complete(&log);
    let c = &proxy.counters;
    let (connections, chunks, bytes, stalls) = (
        c.connections.load(Ordering::SeqCst),
        c.chunks.load(Ordering::SeqCst),
        c.bytes.load(Ordering::SeqCst),
        c.stalls.load(Ordering::SeqCst),
    );
    // The auctioneer, the collector and every agent came through it.
    assert!(
        connections >= u64::from(PATIENTS) + 2,
        "{connections} connections"
    );
    assert!(bytes > 0);
    eprintln!(
        "netns: ran {name} in {:.1} s: {} steps, {connections} connections, {chunks} chunks, \
         {bytes} bytes, {stalls} stalls",
        started.elapsed().as_secs_f64(),
        j.logged()
    );
}

/// The `agent` and `auctioneer` a launch starts, through wrapper scripts in
/// a directory of their own (`AUCMDP_BIN_DIR`): the auctioneer in the
/// router's namespace (with `--report-timeout-ms REPORT_MS`), the agents
/// of `moved` in host `b`'s, the others where the launch is.
fn wrappers(dir: &Path, r: &Host, b: &Host, moved: &[u32], report_ms: u128) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let out = dir.join("bin");
    std::fs::create_dir_all(&out).expect("wrapper dir");
    let agent = bin("agent").display().to_string();
    let auctioneer = bin("auctioneer").display().to_string();
    let cards: Vec<String> = moved
        .iter()
        .map(|p| format!("*/patient-{p}.json"))
        .collect();
    let scripts = [
        (
            "agent",
            format!(
                "#!/bin/sh\nfor a in \"$@\"; do\n  case \"$a\" in\n    {}) exec ip netns exec {} {agent} \"$@\" ;;\n  esac\ndone\nexec {agent} \"$@\"\n",
                cards.join("|"),
                b.ns
            ),
        ),
        (
            "auctioneer",
            format!(
                "#!/bin/sh\nexec ip netns exec {} {auctioneer} \"$@\" --report-timeout-ms {report_ms}\n",
                r.ns
            ),
        ),
    ];
    for (name, script) in scripts {
        let path = out.join(name);
        std::fs::write(&path, script).expect("write a wrapper");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755))
            .expect("chmod a wrapper");
    }
    out
}

/// zenoh's link lease: a link silent for longer is closed.
const LEASE: Duration = Duration::from_secs(10);

/// The round and report deadlines of the partition tests that outlast
/// them.
const SHORT: Duration = Duration::from_millis(500);

/// The router and the auctioneer on host `r`, the launch (its collector)
/// and agents 0..3 on host `a`, agents 3..6 on host `b`, all through the
/// root's forwarding; with `cut`, once three steps are logged, that host's
/// link goes down for that long, then up again. Round and report deadlines
/// of 500 ms: the cut-off agents are silent (resigned) for the steps the
/// partition lasts, or, past zenoh's 10 s lease, their tokens go and come
/// back (absent, then back, within the 20 s grace period) and they catch up
/// from the log. Either way the run completes, nobody is out, every step
/// is logged once, nobody silent or away is granted anything, the launch
/// exits 0 and what it printed is what replay recomputes; without a
/// partition, it is `simulate`'s document, byte for byte.
/// `cut`: the host whose link goes down, for how long, once the log holds
/// how many steps.
/// `deadline`: the round and report deadlines.
fn three_hosts(name: &str, cut: Option<(&str, Duration, usize)>, deadline: Duration) {
    let net = Net::new(name, &["r", "a", "b"], true);
    let started = Instant::now();
    let (r, a, b) = (
        net.host("r").clone(),
        net.host("a").clone(),
        net.host("b").clone(),
    );
    let dep = deploy("netns-hosts");
    let _router = router(&dep, &r);
    let dir = tempfile::tempdir().expect("temp dir");
    let on_b = [3, 4, 5];
    let bin_dir = wrappers(dir.path(), &r, &b, &on_b, deadline.as_millis());
    let log = dir.path().join("alloc.jsonl");
    let endpoint = format!("tcp/{}:{ROUTER_PORT}", r.addr);
    let deadline_ms = deadline.as_millis().to_string();
    let launched = launch(
        &a,
        &dep,
        &endpoint,
        &log,
        &[
            "--round-timeout-ms",
            &deadline_ms,
            "--pace-ms",
            "100",
            "--grace-ms",
            "20000",
        ],
        Some(&bin_dir),
    );
    let mut steps = None;
    if let Some((role, down, at)) = cut {
        wait_for_steps(&log, at);
        net.set_link(role, false);
        let from = journal(&log).logged();
        std::thread::sleep(down);
        net.set_link(role, true);
        steps = Some((from, journal(&log).logged()));
    }
    let out = launched.wait(RUN_TIMEOUT);
    let err = text(&out.stderr);
    let doc = assert_launch_is_replay(&out, &log, &dep);
    let j = assert_complete(&log);
    assert!(out.status.success(), "exit {:?}: {err}", out.status);
    for s in &j.steps {
        for g in &s.grants {
            assert!(
                s.active.contains(&g[0])
                    && !s.silent.iter().any(|x| x[0] == g[0])
                    && !s.withdrawn.iter().any(|x| x[0] == g[0]),
                "step {}: a grant to patient {}, who did not take part: {s:?}",
                s.step,
                g[0]
            );
        }
    }
    let silent: Vec<[u32; 2]> = j.steps.iter().flat_map(|s| s.silent.clone()).collect();
    let absent = records(&log, "absent");
    let back = records(&log, "back");
    let no_report = records(&log, "no-report");
    let expected = simulate(PATIENTS, MECHANISM, 0, 0);
    let (Some((role, down, at)), Some((from, to))) = (cut, steps) else {
        assert_eq!(text(&out.stdout), expected, "launch against simulate");
        assert!(
            silent.is_empty() && absent.is_empty(),
            "{silent:?} {absent:?}"
        );
        eprintln!(
            "netns: ran {name} in {:.1} s: {} steps",
            started.elapsed().as_secs_f64(),
            j.logged()
        );
        return;
    };
    if down < deadline {
        // A blip: every round and report wait outlasted it, and nobody
        // lost anything.
        assert_eq!(text(&out.stdout), expected, "launch against simulate");
        assert!(
            silent.is_empty() && absent.is_empty() && no_report.is_empty(),
            "silent {silent:?}, absent {absent:?}, no report {no_report:?}"
        );
        eprintln!(
            "netns: ran {name} in {:.1} s: {role}'s link down {down:?} from step {from} to step \
             {to} of {}; equal to simulate",
            started.elapsed().as_secs_f64(),
            j.logged(),
        );
        return;
    }
    let cut_off: Vec<u32> = if role == "b" {
        on_b.to_vec()
    } else {
        (0..PATIENTS).filter(|p| !on_b.contains(p)).collect()
    };
    let is_cut = |v: &serde_json::Value| cut_off.iter().any(|&p| v["patient"] == p);
    let silent_cut = silent.iter().filter(|s| cut_off.contains(&s[0])).count();
    // The partition cost the cut-off agents steps.
    assert!(
        silent_cut > 0 || absent.iter().any(is_cut),
        "the partition is in the log: silent {silent:?}, absent {absent:?}"
    );
    assert!(
        absent.iter().all(is_cut),
        "only the cut-off agents away: {absent:?}"
    );
    if to == j.logged() && at > 3 {
        // Cut over the last steps: the run finished while the cut-off
        // agents' links were dead and their tokens still there; they came
        // back after the finish, to a lingering auctioneer that told them
        // of it, and handed their reports over.
        assert!(silent_cut > 0, "silent {silent:?}");
    } else if down < LEASE {
        // Nobody else lost anything. (Past the lease, zenoh's router stalls
        // all its forwarding while it closes the dead links, so agents on
        // other hosts may be silent too: eclipse-zenoh/zenoh#2718.)
        assert_eq!(
            silent_cut,
            silent.len(),
            "only the cut-off agents were silent: {silent:?}"
        );
    } else {
        // Past the lease, the router closes their sessions: their tokens
        // go, and come back when the agents reconnect.
        assert!(
            absent.iter().any(is_cut) && back.iter().any(is_cut),
            "absent {absent:?}, back {back:?}"
        );
    }
    let expected: serde_json::Value = serde_json::from_str(&expected).expect("json");
    eprintln!(
        "netns: ran {name} in {:.1} s: {role}'s link down {down:?} from step {from} to step \
         {to} of {}; {silent_cut} silent on {role} and {} elsewhere, {} absent, {} back, \
         {} no-report; allocations {} simulate's",
        started.elapsed().as_secs_f64(),
        j.logged(),
        silent.len() - silent_cut,
        absent.len(),
        back.len(),
        no_report.len(),
        if doc["allocations"] == expected["allocations"] {
            "equal to"
        } else {
            "differ from"
        }
    );
}

/// Three hosts and no fault: the router and the auctioneer on one, the
/// launch and half the agents on another, the other half on a third.
#[test]
#[ignore = "needs root and network namespaces: cargo test -p tests netns -- --ignored (CI runs them)"]
fn three_hosts_give_the_simulators_answer() {
    three_hosts("three_hosts_give_the_simulators_answer", None, SHORT);
}

/// A partition shorter than a round deadline (3 s against 10 s): TCP
/// stalls and resumes, every round and report wait outlasts it, and the
/// run is exactly `simulate`'s.
#[test]
#[ignore = "needs root and network namespaces: cargo test -p tests netns -- --ignored (CI runs them)"]
fn a_partition_shorter_than_a_round_deadline_changes_nothing() {
    three_hosts(
        "a_partition_shorter_than_a_round_deadline_changes_nothing",
        Some(("b", Duration::from_secs(3), 3)),
        Duration::from_secs(10),
    );
}

/// A partition shorter than zenoh's link lease but longer than a round
/// deadline: TCP stalls and resumes, the cut-off agents are merely silent
/// at the round deadlines.
#[test]
#[ignore = "needs root and network namespaces: cargo test -p tests netns -- --ignored (CI runs them)"]
fn a_partition_costs_steps_not_the_run() {
    three_hosts(
        "a_partition_costs_steps_not_the_run",
        Some(("b", Duration::from_secs(3), 3)),
        SHORT,
    );
}

/// A partition longer than the lease (10 s): the links go, the tokens go
/// and come back, and the agents catch up from the log.
#[test]
#[ignore = "needs root and network namespaces: cargo test -p tests netns -- --ignored (CI runs them)"]
fn a_partition_past_the_lease_costs_steps_not_the_run() {
    three_hosts(
        "a_partition_past_the_lease_costs_steps_not_the_run",
        Some(("b", Duration::from_secs(12), 3)),
        SHORT,
    );
}

/// The collector's own host (the launch, agents 0..3) cut off past the
/// lease: the reports routed to the collector while its link was dead die
/// with its session, and its session may come back only after the last
/// step; at the end every agent hands its reports over until the collector
/// confirms it holds them all (and the agents on the cut-off host that
/// missed the finish hear it from the lingering auctioneer), so the
/// launch's document is replay's.
#[test]
#[ignore = "needs root and network namespaces: cargo test -p tests netns -- --ignored (CI runs them)"]
fn a_partition_of_the_collectors_host_past_the_lease_loses_no_report() {
    three_hosts(
        "a_partition_of_the_collectors_host_past_the_lease_loses_no_report",
        Some(("a", Duration::from_secs(12), 3)),
        SHORT,
    );
}

/// Host `b` cut off over the run's last steps, past the lease: the run
/// finishes while its agents' links are dead and their tokens still there
/// (the router drops them only at the lease's end). Their tokens then go
/// without a farewell, so the lingering auctioneer waits for them; back,
/// they register, hear the finish, hand their reports over and say their
/// farewell: every process exits 0 and the launch's document is replay's.
#[test]
#[ignore = "needs root and network namespaces: cargo test -p tests netns -- --ignored (CI runs them)"]
fn a_partition_over_the_last_steps_past_the_lease_loses_no_report() {
    three_hosts(
        "a_partition_over_the_last_steps_past_the_lease_loses_no_report",
        Some(("b", Duration::from_secs(12), 34)),
        SHORT,
    );
}

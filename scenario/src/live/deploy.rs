//! `scenario deploy`: one trial of a scenario turned into the files its
//! processes start from, so that no process but this one ever reads the
//! scenario or its seed.
//!
//! - `DIR/ward.json`: the ward, the run's public facts, for the auctioneer
//!   (`protocol::ward`).
//! - `DIR/patient-<p>.json`: patient `p`'s card, for its agent alone
//!   (`agent::card`), mode 0600: its private model, drawn as the simulator
//!   draws it, and its health uniforms for the trial, the numbers the
//!   simulator's stream gives it. With them the deployed run is the
//!   in-process one, bit for bit.
//! - `DIR/users.txt` (0600): one zenoh user per process with a random
//!   password, as `user:password` lines, which the router reads.
//! - `DIR/zenoh/<user>.json5` (0600): each process's zenoh configuration,
//!   with its own credentials only (`auctioneer`, `patient-<p>`, `observer`,
//!   and with `--collector` the experimenter's `collector`).
//! - `DIR/router.json5`: the router's configuration (`scenario router
//!   --zenoh-config`, `zenohd -c`): the dictionary, access control deny by
//!   default with a rule set per user (see `trust`), TLS with `--tls`.
//! - `DIR/tls/` with `--tls`: the run's authority (`ca.pem`) and the
//!   router's certificate and key.
//! - With `--second-router FROM`, for the patients from `FROM` on behind a
//!   second router on another host: `DIR/router-b.json5` (0600, with its
//!   own credentials to join the first router over TLS), its dictionary
//!   of those patients alone `DIR/users-b.txt` (0600), and its
//!   certificate and key in `DIR/tls/`.
//! - `DIR/compose.yml`: a compose override with one agent service per
//!   patient, each given its own card and credentials by read-only volumes,
//!   the ward and its credentials for the auctioneer, and the router's
//!   configuration, every service hardened (read-only root, no
//!   capabilities), and for a patient arriving later an arrival gate that
//!   holds its container until the run is at the step before its arrival
//!   (`docker-compose -f docker-compose.yml -f DIR/compose.yml up -d`).
//!
//! `scenario launch` deploys into a private temporary directory through the
//! same code.

use crate::live::trust::{self, Credentials, Role, Tls, SECOND_ROUTER};
use crate::world::population;
use crate::world::seed::health_uniforms;
use crate::world::trial::Trial;
use agent::belief::BeliefMode;
use agent::card::{check_model, PatientCard};
use agent::PatientModel;
use auctioneer::Mechanism;
use protocol::input::{from_json, InputError};
use protocol::keys::RunId;
use protocol::ward::Ward;
use protocol::PatientId;
use std::collections::BTreeMap;
use std::fs::{DirBuilder, OpenOptions};
use std::io::Write;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// A model given in a file (`--model P=FILE`) for patient `P` instead of
/// the one the scenario draws.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelOverride {
    pub patient: PatientId,
    pub file: PathBuf,
    pub model: PatientModel,
}

impl ModelOverride {
    /// Parses `P=FILE` and reads the model in FILE (a patient model as a
    /// card's `model` field holds it), checked against the trial's sizes.
    pub fn parse(spec: &str, trial: &Trial) -> Result<ModelOverride, String> {
        let Some((p, file)) = spec.split_once('=') else {
            return Err(format!(
                "--model: \"{spec}\": expected PATIENT=FILE, such as 3=model.json"
            ));
        };
        let n = trial.point.point.patients;
        let patient: PatientId = p.parse().ok().filter(|&p| p < n).ok_or_else(|| {
            format!("--model: patient \"{p}\" is not an index below --patients {n}")
        })?;
        let file = PathBuf::from(file);
        let model: PatientModel = net::read_input(&file)
            .and_then(|text| from_json(&text, &file))
            .map_err(|e| format!("--model: {e}"))?;
        let (m, k) = (
            trial.point.point.resources,
            trial.point.point.pathway_length,
        );
        check_model(&model, m, k).map_err(|(field, message)| {
            format!("--model: {}", InputError::field(&file, field, message))
        })?;
        Ok(ModelOverride {
            patient,
            file,
            model,
        })
    }
}

/// How a deployment's processes prove who they are.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TrustOptions {
    /// Also a `collector` user, which may read the reports (the
    /// experimenter's statistics; `scenario launch` needs it).
    pub collector: bool,
    /// Encrypt the links with TLS; the router's certificate is valid for
    /// these host names and addresses.
    pub tls_hosts: Option<Vec<String>>,
    /// A second router, for patients on another host (needs TLS).
    pub second_router: Option<SecondRouterOptions>,
}

/// A second router (`deploy --second-router FROM`): the patients from
/// `from` on connect to it, on their own network, and it joins the first
/// router over TLS as one client that may do what they may.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SecondRouterOptions {
    pub from: PatientId,
    /// The names its certificate is valid for (never the first router's).
    pub hosts: Vec<String>,
}

impl SecondRouterOptions {
    /// Whether the second router can serve a run of `patients` with the
    /// first router's certificate for `tls_hosts` (`None`: no TLS): the
    /// flag's error otherwise.
    pub fn check(&self, patients: u32, tls_hosts: Option<&[String]>) -> Result<(), String> {
        let Some(first) = tls_hosts else {
            return Err(
                "--second-router: the link between the routers crosses hosts: deploy with --tls"
                    .to_string(),
            );
        };
        if self.from >= patients {
            return Err(format!(
                "--second-router: {} is not a patient index below --patients {patients}: the patients from it on connect to the second router",
                self.from
            ));
        }
        // Certificates match names without case and a final dot; a
        // wildcard could cover the first router's names.
        let norm = |h: &str| h.trim_end_matches('.').to_ascii_lowercase();
        if let Some(h) = self.hosts.iter().find(|h| h.contains('*')) {
            return Err(format!(
                "--second-router-host: {h}: a wildcard could cover the first router's names; name each host"
            ));
        }
        if let Some(h) = self
            .hosts
            .iter()
            .find(|h| first.iter().any(|f| norm(f) == norm(h)))
        {
            return Err(format!(
                "--second-router-host: {h} is a name of the first router's certificate too: each router's certificate names that router alone"
            ));
        }
        Ok(())
    }
}

/// The host names the second router's certificate covers by default: the
/// compose service `router-b`.
pub fn default_second_router_hosts() -> Vec<String> {
    vec![trust::SECOND_ROUTER.to_string()]
}

/// Where the second router finds the first: the compose service `router`
/// (a router's `--connect` flag replaces it).
pub const FIRST_ROUTER: &str = "tls/router:7447";

/// The host names a router certificate covers by default: this machine
/// and the compose file's `router` service.
pub fn default_tls_hosts() -> Vec<String> {
    ["localhost", "127.0.0.1", "router"]
        .into_iter()
        .map(str::to_string)
        .collect()
}

/// A trial's ward, every patient's card and every process's credentials,
/// in memory.
#[derive(Clone, Debug)]
pub struct Deployment {
    pub ward: Ward,
    pub cards: Vec<PatientCard>,
    pub credentials: Credentials,
    pub tls: Option<Tls>,
    /// The patients the second router serves (none without one).
    pub behind_second: Vec<PatientId>,
}

/// The ward and the cards of `trial` under `mechanism`, as run `run`, with
/// fresh credentials.
pub fn build(
    trial: &Trial,
    mechanism: Mechanism,
    run: RunId,
    overrides: &[ModelOverride],
    trust_options: &TrustOptions,
) -> anyhow::Result<Deployment> {
    let p = trial.point.point;
    let ward = Ward::new(
        run,
        p.patients,
        p.resources,
        p.pathway_length,
        trial.point.horizon,
        mechanism.name(),
    )
    .and_then(|w| w.for_trial(&trial.scenario.name, trial.draw, trial.trial))
    .and_then(|w| {
        // Beyond the paper: the resources' copies and durations and the
        // patients' arrival steps are the run's public facts.
        let spec = &trial.scenario.ward;
        w.with_ward(
            spec.copies.of(p.resources),
            spec.durations.of(p.resources),
            population::arrivals(trial.scenario.seed, trial.point, spec, trial.draw),
        )
    })
    // Priced beliefs: the auctioneer solves the prices, as the simulator
    // does, only for a mechanism that reads the bids' amounts (the
    // heuristics read none, and their patients plan as the paper's).
    .and_then(|w| {
        let priced = trial.point.beliefs == BeliefMode::Priced && !mechanism.uses_attributes();
        w.with_prices(priced.then_some(trial.point.priced))
    })
    .map_err(|(field, message)| anyhow::anyhow!("the ward's {field}: {message}"))?;
    let seed = trial.scenario.seed;
    let conditions =
        population::conditions_in(seed, trial.point, &trial.scenario.ward, trial.draw)?;
    let (copies, durations) = (
        ward.all_copies(),
        (0..p.resources)
            .map(|r| ward.duration_of(r))
            .collect::<Vec<u32>>(),
    );
    let by_patient: BTreeMap<PatientId, &ModelOverride> =
        overrides.iter().map(|o| (o.patient, o)).collect();
    // Calibrated beliefs are a fixed point over the whole draw: the
    // experimenter computes them before writing any card (with the drawn
    // models: `--model` overrides do not take part in the calibration).
    let calibrated = match trial.point.beliefs {
        BeliefMode::Calibrated => Some(
            crate::sim::calibrate::draw(
                seed,
                trial.point,
                &crate::config::Ward::default(),
                trial.draw,
            )?
            .tables,
        ),
        BeliefMode::Paper | BeliefMode::Learned | BeliefMode::Priced => None,
    };
    let mut cards = Vec::with_capacity(p.patients as usize);
    for i in 0..p.patients {
        let model = match by_patient.get(&i) {
            Some(o) => o.model.clone(),
            None => {
                let mut model = population::patient(seed, trial.point, trial.draw, &conditions, i)?;
                population::fit_to_ward(&mut model, &copies, &durations);
                model
            }
        };
        let table = calibrated
            .as_ref()
            .map(|t| t[i as usize].by_step.clone())
            .unwrap_or_default();
        let uniforms = health_uniforms(seed, p, trial.draw, trial.trial, i, trial.point.horizon);
        let name = card_name(i);
        cards.push(
            PatientCard::new(ward.clone(), i, model, uniforms, Path::new(&name))?.with_beliefs(
                trial.point.beliefs,
                table,
                Path::new(&name),
            )?,
        );
    }
    let second = trust_options.second_router.as_ref();
    if let Some(o) = second {
        o.check(p.patients, trust_options.tls_hosts.as_deref())
            .map_err(anyhow::Error::msg)?;
    }
    let credentials = Credentials::generate(p.patients, trust_options.collector, second.is_some())?;
    let tls = match &trust_options.tls_hosts {
        Some(hosts) => Some(Tls::generate(
            ward.run.as_str(),
            hosts,
            second.map(|o| o.hosts.as_slice()),
        )?),
        None => None,
    };
    Ok(Deployment {
        ward,
        cards,
        credentials,
        tls,
        behind_second: second
            .map(|o| (o.from..p.patients).collect())
            .unwrap_or_default(),
    })
}

/// A process's zenoh configuration file in a deployment directory.
pub fn zenoh_config_path(dir: &Path, role: &Role) -> PathBuf {
    dir.join("zenoh")
        .join(format!("{}.json5", role.user_name()))
}

/// The endpoint the router of a deployment listens on by default: with TLS
/// every interface, without it this host's loopback only, since plain TCP
/// carries the passwords and the messages in the clear. (The compose
/// override has the router listen on every interface of its container,
/// whose port compose publishes on the host's loopback.)
pub fn router_endpoint(deployment: &Deployment) -> &'static str {
    if deployment.tls.is_some() {
        "tls/0.0.0.0:7447"
    } else {
        "tcp/127.0.0.1:7447"
    }
}

/// The second router's configuration, dictionary, certificate and key.
const SECOND_CONFIG: &str = "router-b.json5";
const SECOND_USERS: &str = "users-b.txt";
const SECOND_CERTIFICATE: &str = "router-b.pem";
const SECOND_KEY: &str = "router-b-key.pem";

/// `patient-<p>.json`.
pub fn card_name(patient: PatientId) -> String {
    format!("patient-{patient}.json")
}

/// Where a deployment's files are.
#[derive(Clone, Debug)]
pub struct Written {
    pub dir: PathBuf,
    pub ward: PathBuf,
    pub cards: Vec<PathBuf>,
    pub users: PathBuf,
    pub router: PathBuf,
    /// The second router's configuration, if there is one.
    pub second_router: Option<PathBuf>,
    pub compose: PathBuf,
}

impl Written {
    /// The zenoh configuration file of `role`.
    pub fn zenoh_config(&self, role: &Role) -> PathBuf {
        zenoh_config_path(&self.dir, role)
    }
}

/// Writes `deployment` into `dir` (created with mode 0700 if it does not
/// exist): the ward, one card per patient (mode 0600) and the compose
/// override.
pub fn write(deployment: &Deployment, dir: &Path) -> anyhow::Result<Written> {
    make_dir(dir)?;
    let dir = std::fs::canonicalize(dir)
        .map_err(|e| anyhow::anyhow!("resolving {}: {e}", dir.display()))?;
    // The compose override and the router's configuration name the files
    // by this path: refuse what YAML, compose's volume syntax or its
    // variable interpolation would read otherwise.
    let shown = dir.display().to_string();
    if let Some(c) = shown
        .chars()
        .find(|c| matches!(c, ':' | '"' | '\\' | '$') || c.is_control())
    {
        anyhow::bail!(
            "--out: {shown}: the path has the character {c:?}, which the compose override and the router's configuration cannot carry; deploy into another directory"
        );
    }
    let ward = dir.join("ward.json");
    write_file(&ward, deployment.ward.to_json().as_bytes(), 0o644)?;
    let mut cards = Vec::with_capacity(deployment.cards.len());
    for card in &deployment.cards {
        let path = dir.join(card_name(card.patient));
        write_file(&path, card.to_json().as_bytes(), 0o600)?;
        cards.push(path);
    }
    let users = dir.join("users.txt");
    write_file(
        &users,
        deployment.credentials.dictionary().as_bytes(),
        0o600,
    )?;
    let tls_dir = dir.join("tls");
    let tls_paths = match &deployment.tls {
        None => None,
        Some(tls) => {
            make_dir(&tls_dir)?;
            let (ca, cert, key) = (
                tls_dir.join("ca.pem"),
                tls_dir.join("router.pem"),
                tls_dir.join("router-key.pem"),
            );
            write_file(&ca, tls.ca_pem.as_bytes(), 0o644)?;
            write_file(&cert, tls.router_pem.as_bytes(), 0o644)?;
            write_file(&key, tls.router_key_pem.as_bytes(), 0o600)?;
            Some((ca, cert, key))
        }
    };
    let paths = trust::Paths {
        users: &users,
        tls: tls_paths
            .as_ref()
            .map(|(a, b, c)| (a.as_path(), b.as_path(), c.as_path())),
    };
    make_dir(&dir.join("zenoh"))?;
    for (role, user) in &deployment.credentials.users {
        // The second router's credentials are in its own configuration.
        if *role == Role::SecondRouter {
            continue;
        }
        let config = trust::client_config(user, &paths);
        write_file(
            &zenoh_config_path(&dir, role),
            pretty(&config).as_bytes(),
            0o600,
        )?;
    }
    let router = dir.join("router.json5");
    let router_config = trust::router_config(
        &deployment.ward,
        &deployment.credentials,
        &paths,
        router_endpoint(deployment),
        &deployment.behind_second,
    );
    write_file(&router, pretty(&router_config).as_bytes(), 0o644)?;
    let second_router = match (
        &deployment.tls,
        &tls_paths,
        deployment.credentials.user(&Role::SecondRouter),
    ) {
        (
            Some(Tls {
                second: Some(cert), ..
            }),
            Some((ca, _, _)),
            Some(user),
        ) => {
            let users_b = dir.join(SECOND_USERS);
            let behind = &deployment.behind_second;
            write_file(
                &users_b,
                deployment
                    .credentials
                    .dictionary_of(|r| matches!(r, Role::Patient(p) if behind.contains(p)))
                    .as_bytes(),
                0o600,
            )?;
            let (pem, key) = (tls_dir.join(SECOND_CERTIFICATE), tls_dir.join(SECOND_KEY));
            write_file(&pem, cert.pem.as_bytes(), 0o644)?;
            write_file(&key, cert.key_pem.as_bytes(), 0o600)?;
            let config = trust::second_router_config(
                &deployment.ward,
                user,
                &trust::Paths {
                    users: &users_b,
                    tls: Some((ca, &pem, &key)),
                },
                router_endpoint(deployment),
                FIRST_ROUTER,
                behind,
            );
            let path = dir.join(SECOND_CONFIG);
            // It holds the second router's own password.
            write_file(&path, pretty(&config).as_bytes(), 0o600)?;
            Some(path)
        }
        _ => None,
    };
    remove_stale(&dir, deployment)?;
    let compose = dir.join("compose.yml");
    let owner = std::fs::metadata(&ward)
        .map(|m| (m.uid(), m.gid()))
        .map_err(|e| anyhow::anyhow!("reading {}: {e}", ward.display()))?;
    write_file(
        &compose,
        compose_override(deployment, &dir, owner).as_bytes(),
        0o644,
    )?;
    Ok(Written {
        dir,
        ward,
        cards,
        users,
        router,
        second_router,
        compose,
    })
}

/// Removes what an earlier deployment into the same directory left and this
/// one does not have: cards and credentials of patients past this run's,
/// the TLS files of a deployment with TLS when this one has none, and the
/// second router's files when this one has no second router.
fn remove_stale(dir: &Path, deployment: &Deployment) -> anyhow::Result<()> {
    let cards: Vec<String> = deployment
        .cards
        .iter()
        .map(|c| card_name(c.patient))
        .collect();
    let configs: Vec<String> = deployment
        .credentials
        .users
        .iter()
        .map(|(r, _)| format!("{}.json5", r.user_name()))
        .collect();
    let remove = |path: PathBuf| {
        std::fs::remove_file(&path)
            .map_err(|e| anyhow::anyhow!("removing the stale {}: {e}", path.display()))
    };
    for (sub, keep, is_ours) in [
        (
            dir.to_path_buf(),
            &cards,
            (|n: &str| n.starts_with("patient-") && n.ends_with(".json")) as fn(&str) -> bool,
        ),
        (dir.join("zenoh"), &configs, |n: &str| n.ends_with(".json5")),
    ] {
        let Ok(entries) = std::fs::read_dir(&sub) else {
            continue;
        };
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if is_ours(&name) && !keep.contains(&name) {
                remove(entry.path())?;
            }
        }
    }
    let mut stale = Vec::new();
    if deployment.tls.is_none() {
        stale.extend(["ca.pem", "router.pem", "router-key.pem"].map(|n| dir.join("tls").join(n)));
    }
    if deployment.behind_second.is_empty() {
        stale.extend([
            dir.join(SECOND_CONFIG),
            dir.join(SECOND_USERS),
            dir.join("tls").join(SECOND_CERTIFICATE),
            dir.join("tls").join(SECOND_KEY),
        ]);
    }
    for path in stale {
        if path.exists() {
            remove(path)?;
        }
    }
    Ok(())
}

fn pretty(value: &serde_json::Value) -> String {
    let mut s = serde_json::to_string_pretty(value).unwrap_or_default();
    s.push('\n');
    s
}

/// Creates `dir` with mode 0700 if it does not exist.
fn make_dir(dir: &Path) -> anyhow::Result<()> {
    if !dir.exists() {
        DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(dir)
            .map_err(|e| anyhow::anyhow!("creating {}: {e}", dir.display()))?;
    }
    Ok(())
}

/// An existing deployment in `dir`, checked against `expected` (the same
/// trial built afresh): its ward and every card must be byte for byte the
/// trial's, and its credentials must be there, the collector's included.
pub fn open(dir: &Path, expected: &Deployment) -> anyhow::Result<Written> {
    let dir = std::fs::canonicalize(dir)
        .map_err(|e| anyhow::anyhow!("--deploy: {}: {e}", dir.display()))?;
    let read = |path: &Path| {
        std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("--deploy: {}: {e}", path.display()))
    };
    let ward = dir.join("ward.json");
    if read(&ward)? != expected.ward.to_json() {
        anyhow::bail!(
            "--deploy: {} is not this trial's ward (run {}, {} patients, {}): deploy it with the same flags",
            ward.display(),
            expected.ward.run,
            expected.ward.patients,
            expected.ward.mechanism
        );
    }
    let mut cards = Vec::with_capacity(expected.cards.len());
    for card in &expected.cards {
        let path = dir.join(card_name(card.patient));
        if read(&path)? != card.to_json() {
            anyhow::bail!(
                "--deploy: {} is not this trial's card of patient {}",
                path.display(),
                card.patient
            );
        }
        cards.push(path);
    }
    // The router's configuration names the dictionary (and the TLS files)
    // by absolute path: they must be this directory's, not those of the
    // place it was deployed to before a move or a copy.
    let router_json5 = read(&dir.join("router.json5"))?;
    let users_path = dir.join("users.txt").display().to_string();
    if !router_json5.contains(&format!("\"{users_path}\"")) {
        anyhow::bail!(
            "--deploy: {} does not name {users_path}: the deployment was moved or copied after `scenario deploy`; deploy it again where it is to run",
            dir.join("router.json5").display()
        );
    }
    let written = Written {
        ward,
        cards,
        users: dir.join("users.txt"),
        router: dir.join("router.json5"),
        second_router: Some(dir.join(SECOND_CONFIG)).filter(|p| p.is_file()),
        compose: dir.join("compose.yml"),
        dir,
    };
    let mut needed = vec![written.users.clone(), written.router.clone()];
    needed.extend(
        expected
            .credentials
            .users
            .iter()
            .map(|(role, _)| written.zenoh_config(role)),
    );
    for path in needed {
        if !path.is_file() {
            anyhow::bail!(
                "--deploy: {} is missing{}",
                path.display(),
                if path.ends_with("collector.json5") {
                    ": `scenario launch` reads the reports as the collector; deploy with --collector"
                } else {
                    ""
                }
            );
        }
    }
    Ok(written)
}

/// Writes `bytes` to `path` with `mode`, whatever the file had before.
fn write_file(path: &Path, bytes: &[u8], mode: u32) -> anyhow::Result<()> {
    let fail = |e: std::io::Error| anyhow::anyhow!("writing {}: {e}", path.display());
    // Never through a symbolic link someone left in the directory.
    let mut file = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(mode)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
        .map_err(fail)?;
    // An existing file keeps its mode through `open`: set it.
    file.set_permissions(std::fs::Permissions::from_mode(mode))
        .map_err(fail)?;
    file.write_all(bytes).map_err(fail)?;
    file.sync_all().map_err(fail)
}

/// The compose override: the router's configuration, the ward and the
/// auctioneer's credentials for the auctioneer, and one agent service per
/// patient with its own card and credentials only, by read-only volumes
/// with this machine's absolute paths. Every service runs as `owner` (the
/// deploying user, who owns the 0600 files), with a read-only root file
/// system, no capabilities and no way to gain privileges. A patient
/// arriving at step `a > 1` has its container wait for the arrival gate
/// `arrival-<a>`, a service without network that exits once the
/// auctioneer's log holds `a - 1` steps (`scenario wait-step`, from the
/// image: the reader `scenario launch` watches the log with): its agent
/// starts, and registers,
/// in the middle of the run, when `scenario launch` would start it. With a
/// second router, the override gives it its configuration, dictionary and
/// certificate, and puts each patient on its own router's network, to go
/// over docker-compose.hosts.yml.
pub fn compose_override(deployment: &Deployment, dir: &Path, owner: (u32, u32)) -> String {
    let ward = &deployment.ward;
    let (uid, gid) = owner;
    let scheme = if deployment.tls.is_some() {
        "tls"
    } else {
        "tcp"
    };
    let ro = |host: PathBuf, inside: &str| format!("      - \"{}:{inside}:ro\"\n", host.display());
    let same = |host: PathBuf| ro(host.clone(), &host.display().to_string());
    let tls_files = |with_key: bool| -> String {
        if deployment.tls.is_none() {
            return String::new();
        }
        let mut v = same(dir.join("tls/ca.pem"));
        if with_key {
            v.push_str(&same(dir.join("tls/router.pem")));
            v.push_str(&same(dir.join("tls/router-key.pem")));
        }
        v
    };
    // What every service of the run has (the compose file gives the same
    // to the router and the auctioneer).
    let hardened = "    init: true\n    read_only: true\n    cap_drop:\n      - ALL\n    security_opt:\n      - no-new-privileges:true\n";
    let mut out = format!(
        "# Written by `scenario deploy` for run {run} ({n} patients, {mechanism}).\n\
         # Use it over the repository's compose file:\n\
         #   docker-compose -f docker-compose.yml -f {compose} up -d\n\
         # Each agent service sees its own patient card and credentials only;\n\
         # the auctioneer sees the ward (public facts) and its credentials,\n\
         # never a card; an arrival gate sees the auctioneer's log and has no\n\
         # network. The router enforces {dir}/router.json5.\n\
         services:\n  router:\n    user: \"{uid}:{gid}\"\n    command:\n      - -c\n      - /etc/zenoh/router.json5\n      - --listen\n      - {scheme}/0.0.0.0:7447\n    volumes:\n{router_vol}{users_vol}{router_tls}\n  auctioneer:\n    user: \"{uid}:{gid}\"\n    volumes:\n{ward_vol}{auct_vol}{client_tls}    command:\n      - auctioneer\n      - --ward=/ward/ward.json\n      - --zenoh-config=/zenoh/auctioneer.json5\n      - --log=/data/allocations.jsonl\n      - --join-timeout=600\n      - --connect={scheme}/router:7447\n      - --connect-timeout-ms=120000\n",
        run = ward.run,
        n = ward.patients,
        mechanism = ward.mechanism,
        compose = dir.join("compose.yml").display(),
        dir = dir.display(),
        router_vol = ro(dir.join("router.json5"), "/etc/zenoh/router.json5"),
        users_vol = same(dir.join("users.txt")),
        router_tls = tls_files(true),
        ward_vol = ro(dir.join("ward.json"), "/ward/ward.json"),
        auct_vol = ro(zenoh_config_path(dir, &Role::Auctioneer), "/zenoh/auctioneer.json5"),
        client_tls = tls_files(false),
    );
    let gated = |p: PatientId| Some(ward.arrival_of(p)).filter(|&a| a > 1);
    // One gate per arrival step, in step order.
    let gates: Vec<u32> = deployment
        .cards
        .iter()
        .filter_map(|c| gated(c.patient))
        .collect::<std::collections::BTreeSet<u32>>()
        .into_iter()
        .collect();
    for a in gates {
        out.push_str(&format!(
            "\n  arrival-{a}:\n    image: aucmdp:latest\n    user: \"{uid}:{gid}\"\n    network_mode: none\n{hardened}    volumes:\n      - \"${{AUCMDP_OUT:-./out}}:/log:ro\"\n    command:\n      - scenario\n      - wait-step\n      - /log/allocations.jsonl\n      - \"{steps}\"\n",
            steps = a - 1,
        ));
    }
    let apart = !deployment.behind_second.is_empty();
    if apart {
        out.push_str(&format!(
            "\n  {SECOND_ROUTER}:\n    user: \"{uid}:{gid}\"\n    command:\n      - -c\n      - /etc/zenoh/router.json5\n    volumes:\n{config}{users}{ca}{cert}{key}",
            config = ro(dir.join(SECOND_CONFIG), "/etc/zenoh/router.json5"),
            users = same(dir.join(SECOND_USERS)),
            ca = same(dir.join("tls/ca.pem")),
            cert = same(dir.join("tls").join(SECOND_CERTIFICATE)),
            key = same(dir.join("tls").join(SECOND_KEY)),
        ));
    }
    for card in &deployment.cards {
        let p = card.patient;
        // With a second router, each patient is on its router's network
        // alone (docker-compose.hosts.yml).
        let (router, network) = if deployment.behind_second.contains(&p) {
            (SECOND_ROUTER, "    networks:\n      - ward-b\n")
        } else if apart {
            ("router", "    networks:\n      - ward-a\n")
        } else {
            ("router", "")
        };
        let gate = gated(p)
            .map(|a| {
                format!("      arrival-{a}:\n        condition: service_completed_successfully\n")
            })
            .unwrap_or_default();
        out.push_str(&format!(
            "\n  patient-{p}:\n    image: aucmdp:latest\n    user: \"{uid}:{gid}\"\n    restart: on-failure:5\n{hardened}    depends_on:\n      {router}:\n        condition: service_started\n      auctioneer:\n        condition: service_started\n{gate}{network}    environment:\n      RUST_LOG: warn\n    volumes:\n{card}{creds}{tls}    command:\n      - agent\n      - --card=/card/patient.json\n      - --zenoh-config=/zenoh/patient.json5\n      - --join-timeout=600\n      - --connect={scheme}/{router}:7447\n      - --connect-timeout-ms=120000\n",
            card = ro(dir.join(card_name(p)), "/card/patient.json"),
            creds = ro(zenoh_config_path(dir, &Role::Patient(p)), "/zenoh/patient.json5"),
            tls = tls_files(false),
        ));
    }
    out
}

/// A note for a seed a search can find: the derivation of every model and
/// stream is public, so anyone holding one card could try seeds until its
/// model comes out, and then rebuild every other card.
pub fn weak_seed_note(seed: u64) -> Option<String> {
    (seed < 1 << 40).then(|| {
        format!(
            "note: the scenario's seed {seed} is small enough to find by search from any one card's model or uniforms, which would give every other patient's card; for a ward whose models must stay private, use a seed drawn at random over 64 bits"
        )
    })
}

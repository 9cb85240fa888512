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
//! - `DIR/compose.yml`: a compose override with one agent service per
//!   patient, each given its own card by a read-only volume, and the ward
//!   for the auctioneer (`docker compose -f docker-compose.yml -f
//!   DIR/compose.yml up`).
//!
//! `scenario launch` deploys into a private temporary directory through the
//! same code.

use crate::population;
use crate::trial::Trial;
use agent::card::{check_model, PatientCard};
use agent::seed::health_uniforms;
use agent::PatientModel;
use auctioneer::Mechanism;
use protocol::input::{from_json, InputError};
use protocol::keys::RunId;
use protocol::ward::Ward;
use protocol::PatientId;
use std::collections::BTreeMap;
use std::fs::{DirBuilder, OpenOptions};
use std::io::Write;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt, PermissionsExt};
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
        let model: PatientModel = InputError::read(&file)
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

/// A trial's ward and every patient's card, in memory.
#[derive(Clone, Debug)]
pub struct Deployment {
    pub ward: Ward,
    pub cards: Vec<PatientCard>,
}

/// The ward and the cards of `trial` under `mechanism`, as run `run`.
pub fn build(
    trial: &Trial,
    mechanism: Mechanism,
    run: RunId,
    overrides: &[ModelOverride],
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
    .map_err(|(field, message)| anyhow::anyhow!("the ward's {field}: {message}"))?;
    let seed = trial.scenario.seed;
    let conditions = population::conditions(seed, trial.point, trial.draw)?;
    let by_patient: BTreeMap<PatientId, &ModelOverride> =
        overrides.iter().map(|o| (o.patient, o)).collect();
    let mut cards = Vec::with_capacity(p.patients as usize);
    for i in 0..p.patients {
        let model = match by_patient.get(&i) {
            Some(o) => o.model.clone(),
            None => population::patient(seed, trial.point, trial.draw, &conditions, i)?,
        };
        let uniforms = health_uniforms(seed, p, trial.draw, trial.trial, i, trial.point.horizon);
        let name = card_name(i);
        cards.push(PatientCard::new(
            ward.clone(),
            i,
            model,
            uniforms,
            Path::new(&name),
        )?);
    }
    Ok(Deployment { ward, cards })
}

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
    pub compose: PathBuf,
}

/// Writes `deployment` into `dir` (created with mode 0700 if it does not
/// exist): the ward, one card per patient (mode 0600) and the compose
/// override.
pub fn write(deployment: &Deployment, dir: &Path) -> anyhow::Result<Written> {
    if !dir.exists() {
        DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(dir)
            .map_err(|e| anyhow::anyhow!("creating {}: {e}", dir.display()))?;
    }
    let dir = std::fs::canonicalize(dir)
        .map_err(|e| anyhow::anyhow!("resolving {}: {e}", dir.display()))?;
    let ward = dir.join("ward.json");
    write_file(&ward, deployment.ward.to_json().as_bytes(), 0o644)?;
    let mut cards = Vec::with_capacity(deployment.cards.len());
    for card in &deployment.cards {
        let path = dir.join(card_name(card.patient));
        write_file(&path, card.to_json().as_bytes(), 0o600)?;
        cards.push(path);
    }
    let compose = dir.join("compose.yml");
    write_file(
        &compose,
        compose_override(deployment, &dir).as_bytes(),
        0o644,
    )?;
    Ok(Written {
        dir,
        ward,
        cards,
        compose,
    })
}

/// Writes `bytes` to `path` with `mode`, whatever the file had before.
fn write_file(path: &Path, bytes: &[u8], mode: u32) -> anyhow::Result<()> {
    let fail = |e: std::io::Error| anyhow::anyhow!("writing {}: {e}", path.display());
    let mut file = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(mode)
        .open(path)
        .map_err(fail)?;
    // An existing file keeps its mode through `open`: set it.
    file.set_permissions(std::fs::Permissions::from_mode(mode))
        .map_err(fail)?;
    file.write_all(bytes).map_err(fail)?;
    file.sync_all().map_err(fail)
}

/// The compose override: the ward for the auctioneer service of
/// `docker-compose.yml`, and one agent service per patient, each with its
/// own card only, by read-only volumes with this machine's absolute paths.
pub fn compose_override(deployment: &Deployment, dir: &Path) -> String {
    let ward = &deployment.ward;
    let mut out = format!(
        "# Written by `scenario deploy` for run {run} ({n} patients, {mechanism}).\n\
         # Use it over the repository's compose file:\n\
         #   docker compose -f docker-compose.yml -f {compose} up\n\
         # Each agent service sees its own patient card only; the auctioneer\n\
         # sees the ward (public facts), never a card.\n\
         services:\n  auctioneer:\n    volumes:\n      - {ward_path}:/ward/ward.json:ro\n",
        run = ward.run,
        n = ward.patients,
        mechanism = ward.mechanism,
        compose = dir.join("compose.yml").display(),
        ward_path = dir.join("ward.json").display(),
    );
    for card in &deployment.cards {
        let p = card.patient;
        out.push_str(&format!(
            "\n  patient-{p}:\n    image: aucmdp:latest\n    depends_on:\n      - router\n      - auctioneer\n    environment:\n      RUST_LOG: warn\n    volumes:\n      - {card}:/card/patient.json:ro\n    command:\n      - agent\n      - --card=/card/patient.json\n      - --join-timeout=600\n      - --connect=tcp/router:7447\n      - --connect-timeout-ms=120000\n",
            card = dir.join(card_name(p)).display(),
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

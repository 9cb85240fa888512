//! What the commands share: the size flags, the shard flags, the JSON
//! printer, the progress bar and the checks of flags several commands
//! take (the one-line input error, exit status 2, and the checks the
//! library's commands make too are `scenario::commands::flags`'s). Each
//! command is a file of its own, with its flags (`Args`) and its `run`;
//! the commands that build a document from a scenario (`simulate`,
//! `inspect`, `allocate`, `optimum`, `bound`) parse their flags into the
//! library's request and print what it returns.

pub mod allocate;
pub mod bound;
pub mod collect;
pub mod deploy;
pub mod inspect;
pub mod launch;
pub mod merge;
pub mod optimum;
pub mod replay;
pub mod router;
pub mod run;
pub mod simulate;
pub mod soak;
pub mod wait_step;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget};
use scenario::commands::flags::SizeFlags;
use scenario::sim::experiment::Cell;
use scenario::sim::shard::Shard;
use scenario::world::trial::{FlagError, Sizes, Trial};
use scenario::{Method, Scenario};
use std::io::{IsTerminal, Write};
use std::path::Path;

pub(crate) use scenario::commands::flags::{bid_mechanisms, check_figure, input, method};

/// The size of the population to draw.
#[derive(clap::Args, Debug)]
pub(crate) struct SizeArgs {
    /// The number of patients N.
    #[arg(long)]
    pub(crate) patients: u32,
    /// The number of resources M; needed only when the scenario sweeps it.
    #[arg(long)]
    pub(crate) resources: Option<u32>,
    /// The pathway length K; needed only when the scenario sweeps it.
    #[arg(long)]
    pub(crate) pathway_length: Option<u32>,
    /// The belief mode (paper, learned, calibrated); needed only when the
    /// scenario sweeps `beliefs`.
    #[arg(long)]
    pub(crate) beliefs: Option<String>,
    /// The Poisson arrival rate, patients per step (any valid rate, like
    /// --patients); needed only when the scenario sweeps `[arrivals] rate`.
    #[arg(long, value_name = "R", allow_negative_numbers = true)]
    pub(crate) rate: Option<f64>,
}

impl SizeArgs {
    /// The flags as the library's commands take them.
    pub(crate) fn flags(&self) -> SizeFlags {
        SizeFlags {
            patients: self.patients,
            resources: self.resources,
            pathway_length: self.pathway_length,
            beliefs: self.beliefs.clone(),
            rate: self.rate,
        }
    }

    pub(crate) fn sizes(&self) -> Result<Sizes, FlagError> {
        self.flags().sizes()
    }
}

pub(crate) fn print_json(value: &serde_json::Value) -> Result<()> {
    let mut stdout = std::io::stdout().lock();
    serde_json::to_writer(&mut stdout, value)?;
    writeln!(stdout)?;
    Ok(())
}

/// `--shard` and `--shards`: which share of a sweep's cells to run.
#[derive(clap::Args, Debug)]
pub(crate) struct ShardArgs {
    /// Run only the K-th (from 0) of N disjoint shares of the cells (point
    /// x draw), of about equal work, and write their raw results to
    /// `--out DIR` for `scenario merge`. `slurm` takes K and N from the job
    /// array (SLURM_ARRAY_TASK_ID less SLURM_ARRAY_TASK_MIN, and
    /// SLURM_ARRAY_TASK_COUNT); `k8s` takes K from an Indexed Job's
    /// JOB_COMPLETION_INDEX and N from --shards.
    #[arg(long, value_name = "K/N|slurm|k8s")]
    pub(crate) shard: Option<String>,
    /// N, with --shard k8s: the Indexed Job's completions.
    #[arg(long, value_name = "N")]
    pub(crate) shards: Option<u32>,
}

impl ShardArgs {
    /// The shard to run, or `None` for the whole sweep.
    pub(crate) fn resolve(&self) -> Result<Option<Shard>> {
        let env = |name: &str| std::env::var(name).ok();
        let shard = match (self.shard.as_deref(), self.shards) {
            (None, None) => return Ok(None),
            (None, Some(_)) => bail!(input("--shards: only with --shard k8s")),
            (Some("slurm"), None) => Shard::from_slurm(env),
            (Some("k8s"), Some(n)) => Shard::from_k8s(env, n),
            (Some("k8s"), None) => bail!(input(
                "--shard k8s: needs --shards N, the Indexed Job's completions"
            )),
            (Some(other), Some(_)) => bail!(input(format!(
                "--shards: only with --shard k8s, not --shard {other}"
            ))),
            (Some(text), None) => Shard::parse(text),
        };
        let shard = shard.map_err(|e| {
            input(format!(
                "--shard {}: {e}",
                self.shard.as_deref().unwrap_or_default()
            ))
        })?;
        Ok(Some(shard))
    }
}

/// A scenario file parsed, with its bytes as text (a shard's file carries
/// them, and their digest).
pub(crate) fn load_with_text(file: &Path) -> Result<(Scenario, String)> {
    let text = std::fs::read_to_string(file).map_err(|e| protocol::input::InputError {
        file: file.to_path_buf(),
        field: None,
        message: format!("cannot read the file: {e}"),
    })?;
    Ok((Scenario::parse(&text, file)?, text))
}

/// Writes a shard's raw results to `--out DIR` and says where on stderr.
pub(crate) fn write_shard(
    file: &Path,
    text: &str,
    scenario: &Scenario,
    shard: Shard,
    cells: Vec<Cell>,
    results: scenario::output::partial::Results,
    out: &Path,
) -> Result<()> {
    let n_cells = cells.len();
    let partial =
        scenario::output::partial::Partial::new(file, text, scenario, shard, cells, results);
    let path = partial
        .write(out)
        .with_context(|| format!("writing shard {shard} into {}", out.display()))?;
    eprintln!(
        "shard {shard}: {n_cells} cells written to {}",
        path.display()
    );
    Ok(())
}

/// The flags a shard leaves to `scenario merge`, refused with --shard:
/// (flag, whether given).
pub(crate) fn refuse_with_shard(flags: &[(&str, bool)]) -> Result<()> {
    if let Some((flag, _)) = flags.iter().find(|(_, given)| *given) {
        bail!(input(format!(
            "{flag}: a shard writes raw results only; give {flag} to `scenario merge`"
        )));
    }
    Ok(())
}

/// `--out DIR` of a command whose only output file is its shard's (optimum,
/// bound): needed with --shard, refused without it; and the flags the
/// shard leaves to `scenario merge` refused with it.
pub(crate) fn shard_out(
    shard: Option<Shard>,
    out: Option<&Path>,
    left_to_merge: &[(&str, bool)],
) -> Result<()> {
    match (shard, out) {
        (Some(_), out) => {
            refuse_with_shard(left_to_merge)?;
            if out.is_none() {
                bail!(input(
                    "--shard: needs --out DIR, where the shard's file goes"
                ));
            }
            Ok(())
        }
        (None, Some(_)) => bail!(input(
            "--out: only with --shard (the shard's file goes there)"
        )),
        (None, None) => Ok(()),
    }
}

/// The cells a sharded command runs, with a one-line estimate of their
/// work on stderr: the whole sweep's, or the shard's share of it.
pub(crate) fn shard_cells(
    file: &Path,
    scenario: &Scenario,
    command: scenario::sim::shard::Command,
    shard: Option<Shard>,
) -> Vec<Cell> {
    use scenario::sim::shard;
    let all = shard::all_cells(scenario, command);
    let Some(s) = shard else {
        return all;
    };
    let total: f64 = shard::costs(scenario, command, &all).iter().sum();
    let mine = shard::cells_of(scenario, command, s);
    let work: f64 = mine.iter().map(|(_, c)| c).sum();
    eprintln!(
        "{}: shard {s}: {} of {} cells, about {} of work on one core (the whole sweep: about {})",
        file.display(),
        mine.len(),
        all.len(),
        human_seconds(work),
        human_seconds(total)
    );
    mine.into_iter().map(|(c, _)| c).collect()
}

/// Seconds as a person reads them: `40 s`, `12.5 min`, `3.1 h`.
pub(crate) fn human_seconds(s: f64) -> String {
    if s < 10.0 {
        format!("{s:.3} s")
    } else if s < 120.0 {
        format!("{s:.1} s")
    } else if s < 7200.0 {
        format!("{:.1} min", s / 60.0)
    } else {
        format!("{:.1} h", s / 3600.0)
    }
}

/// A progress bar over `cells` cells, drawn on a terminal only.
pub(crate) fn progress(cells: usize) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(cells as u64), ProgressDrawTarget::stderr());
    if !std::io::stderr().is_terminal() {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    bar
}

/// The bid mechanism a networked run uses: UCT reads every model, so it
/// cannot be deployed.
pub(crate) fn bid_mechanism(name: &str) -> Result<(Method, auctioneer::Mechanism)> {
    let method = method(name)?;
    match method {
        Method::Auction(m) => Ok((method, m)),
        Method::Uct => bail!(input(format!(
            "--mechanism: {method} is a centralised planner that reads every patient's model; only the bid mechanisms run as processes"
        ))),
    }
}

pub(crate) fn model_overrides(
    specs: &[String],
    trial: &Trial,
) -> Result<Vec<scenario::live::deploy::ModelOverride>> {
    let mut out: Vec<scenario::live::deploy::ModelOverride> = Vec::new();
    for spec in specs {
        let o = scenario::live::deploy::ModelOverride::parse(spec, trial).map_err(input)?;
        if out.iter().any(|x| x.patient == o.patient) {
            bail!(input(format!(
                "--model: patient {} is given twice",
                o.patient
            )));
        }
        out.push(o);
    }
    Ok(out)
}

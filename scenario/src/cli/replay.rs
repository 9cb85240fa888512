//! `scenario replay`: a run recomputed from its log and its cards.

use super::print_json;
use anyhow::Result;
use protocol::input::InputError;
use scenario::output::report;
use std::path::PathBuf;

/// The command's flags.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The auctioneer's JSON-lines log (`launch --log FILE`, or the
    /// auctioneer's own).
    pub log: PathBuf,
    /// The deployment the run was started from (`scenario deploy --out
    /// DIR`): DIR/ward.json and DIR/patient-<p>.json.
    #[arg(long = "deploy", value_name = "DIR")]
    pub deployment: PathBuf,
    /// Print exactly one JSON document (`simulate`'s).
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let (log, dir, json) = (args.log.as_path(), args.deployment.as_path(), args.json);
    use auctioneer::journal::Journal;
    use scenario::live::replay::{ReplayError, Subject};
    let text = net::read_input(log)?;
    let journal = Journal::parse(&text)
        .map_err(|e| InputError::file(log, format!("not an auctioneer's log: {e}")))?;
    let ward_file = dir.join("ward.json");
    let ward =
        net::read_input(&ward_file).and_then(|t| protocol::ward::Ward::parse(&t, &ward_file))?;
    let card_file = |p: u32| dir.join(scenario::live::deploy::card_name(p));
    let cards = (0..ward.patients)
        .map(|p| {
            let file = card_file(p);
            net::read_input(&file).and_then(|t| agent::card::PatientCard::parse(&t, &file))
        })
        .collect::<Result<Vec<_>, _>>()?;
    if let Some((line, bytes)) = journal.torn {
        eprintln!(
            "warning: {}: line {line} is torn ({bytes} bytes, no newline; a crash mid-write): dropped, replaying the {} steps before it",
            log.display(),
            journal.logged()
        );
    }
    match &journal.finish {
        None => eprintln!(
            "note: {}: no finish record (the run was cut off, or is still under way): replaying its {} logged steps",
            log.display(),
            journal.logged()
        ),
        Some(f) if !f.complete => eprintln!(
            "note: {}: the run was cut short ({}): replaying its {} logged steps",
            log.display(),
            f.reason.as_deref().unwrap_or("no reason given"),
            journal.logged()
        ),
        Some(_) => {}
    }
    let replayed =
        scenario::live::replay::replay(&journal, &ward, &cards).map_err(|e| match e {
            ReplayError::Input {
                subject,
                field,
                message,
            } => {
                let file = match subject {
                    Subject::Log => log.to_path_buf(),
                    Subject::Ward => ward_file.clone(),
                    Subject::Card(p) => card_file(p),
                };
                anyhow::Error::from(InputError::field(&file, field, message))
            }
            mismatch @ ReplayError::Mismatch { .. } => anyhow::anyhow!(
                "{}: the log disagrees with the mechanism: {mismatch}",
                log.display()
            ),
        })?;
    let outcome = &replayed.outcome;
    if json {
        return print_json(&report::simulate_json(
            replayed.patients,
            replayed.method,
            replayed.draw,
            replayed.trial,
            outcome,
        ));
    }
    print!(
        "{}",
        report::trial_text(
            replayed.patients,
            replayed.method,
            replayed.draw,
            replayed.trial,
            outcome
        )
    );
    Ok(())
}

//! A shard's partial result file, and the merge that checks a set of them
//! and puts their raw results back together in the whole run's order.
//!
//! A file holds the shard's raw results (for `run`, every trial's reward,
//! compute seconds and decisions; for `optimum` and `bound`, the per-draw
//! rows), the cells it ran, its coordinates K/N, the scenario's seed and
//! the scenario file's own text with its SHA-256. The digest is of the
//! file's bytes, not of the parsed scenario: the merge runs on another
//! machine with no scenario file, so it parses the text the shards carry,
//! and the digest of exactly those bytes is what it can check them
//! against; and two files that parse alike but differ (a comment, a
//! reordered table) are treated as different experiments, which errs on
//! the side of refusing. Numbers are JSON numbers, which the workspace's
//! `serde_json` (`float_roundtrip`) reads back to the same bits.

use crate::config::Scenario;
use crate::output::report::{BoundRow, OptimumRow};
use crate::sim::experiment::{self, Cell, CellResult};
use crate::sim::shard::{self, Command, Shard, Tagged};
use net::FlagError;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The format's name and version, the first field of every file.
pub const FORMAT: &str = "aucmdp-shard/1";

/// A shard file's name ends in this; `scenario merge` reads every such
/// file of its directories.
pub const SUFFIX: &str = ".shard.json";

/// A shard's raw results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Results {
    Run(Vec<CellResult>),
    Optimum(Vec<Tagged<OptimumRow>>),
    Bound(Vec<Tagged<BoundRow>>),
}

impl Results {
    pub fn command(&self) -> Command {
        match self {
            Results::Run(_) => Command::Run,
            Results::Optimum(_) => Command::Optimum,
            Results::Bound(_) => Command::Bound,
        }
    }
}

/// One shard's file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Partial {
    pub format: String,
    /// The scenario's name.
    pub scenario: String,
    /// The scenario file as the shard was given it: its stem is the
    /// scenario's name when the file has no `name`.
    pub scenario_file: PathBuf,
    /// The SHA-256 of `scenario_text`, in hex.
    pub scenario_sha256: String,
    pub seed: u64,
    pub shard: Shard,
    /// The cells this shard ran, in the order of `crate::sim::shard::all_cells`.
    pub cells: Vec<Cell>,
    pub results: Results,
    /// The scenario file's bytes, as text.
    pub scenario_text: String,
}

/// The SHA-256 of a scenario file's bytes, in hex.
pub fn digest(text: &str) -> String {
    Sha256::digest(text.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The file name of a shard of `name` for `command`.
pub fn file_name(name: &str, command: Command, shard: Shard) -> String {
    format!(
        "{name}.{}.{}-of-{}{SUFFIX}",
        command.name(),
        shard.k,
        shard.n
    )
}

impl Partial {
    pub fn new(
        file: &Path,
        text: &str,
        scenario: &Scenario,
        shard: Shard,
        cells: Vec<Cell>,
        results: Results,
    ) -> Partial {
        Partial {
            format: FORMAT.to_string(),
            scenario: scenario.name.clone(),
            scenario_file: file.to_path_buf(),
            scenario_sha256: digest(text),
            seed: scenario.seed,
            shard,
            cells,
            results,
            scenario_text: text.to_string(),
        }
    }

    /// Writes the file into `dir` (made if need be) under
    /// [`file_name`], whole or not at all: into a temporary file of the
    /// same directory, then renamed, so that a shard killed while writing
    /// leaves no file the merge could take for a whole one.
    pub fn write(&self, dir: &Path) -> std::io::Result<PathBuf> {
        std::fs::create_dir_all(dir)?;
        let name = file_name(&self.scenario, self.results.command(), self.shard);
        let path = dir.join(&name);
        let mut tmp = tempfile::NamedTempFile::new_in(dir)?;
        // Readable by the merge, which on a cluster may run as another
        // user than the shard (the temporary file is private by default).
        tmp.as_file()
            .set_permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644))?;
        serde_json::to_writer(std::io::BufWriter::new(tmp.as_file_mut()), self)?;
        tmp.as_file().sync_all()?;
        tmp.persist(&path).map_err(|e| e.error)?;
        Ok(path)
    }
}

/// The merged shards: the scenario they ran and every cell's raw results,
/// in the whole run's order.
#[derive(Debug)]
pub struct Merged {
    /// The scenario file as the shards name it.
    pub file: PathBuf,
    pub scenario: Scenario,
    pub shards: u32,
    pub results: MergedResults,
}

/// Every cell's raw results, ready for the statistics.
#[derive(Debug)]
pub enum MergedResults {
    /// Every cell of `experiment::cells`, in order.
    Run(Vec<CellResult>),
    /// Every row, in the reports' order.
    Optimum(Vec<OptimumRow>),
    Bound(Vec<BoundRow>),
}

fn bad(path: &Path, msg: impl std::fmt::Display) -> FlagError {
    FlagError(format!("{}: {msg}", path.display()))
}

/// The shard files of `dirs`, each once (a directory given twice is read
/// once), in name order per directory.
fn shard_files(dirs: &[PathBuf]) -> Result<Vec<PathBuf>, FlagError> {
    let mut out: Vec<PathBuf> = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for dir in dirs {
        let entries = std::fs::read_dir(dir)
            .map_err(|e| bad(dir, format!("cannot read the directory: {e}")))?;
        let mut here: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.ends_with(SUFFIX) && !n.starts_with('.'))
            })
            .collect();
        here.sort();
        if here.is_empty() {
            return Err(bad(dir, format!("no shard files (*{SUFFIX})")));
        }
        for p in here {
            let key = std::fs::canonicalize(&p).unwrap_or_else(|_| p.clone());
            if seen.insert(key) {
                out.push(p);
            }
        }
    }
    Ok(out)
}

/// Reads one shard file, checking that it is whole and agrees with itself.
pub fn read(path: &Path) -> Result<Partial, FlagError> {
    let text =
        std::fs::read_to_string(path).map_err(|e| bad(path, format!("cannot read it: {e}")))?;
    let partial: Partial = serde_json::from_str(&text).map_err(|e| {
        bad(
            path,
            format!("not a whole shard file (torn or truncated?): {e}"),
        )
    })?;
    if partial.format != FORMAT {
        return Err(bad(
            path,
            format!("format \"{}\", expected \"{FORMAT}\"", partial.format),
        ));
    }
    if digest(&partial.scenario_text) != partial.scenario_sha256 {
        return Err(bad(
            path,
            "its scenario text does not match its SHA-256 (the file was altered)",
        ));
    }
    Ok(partial)
}

/// Reads every shard file of `dirs` and merges them: all of one command,
/// scenario, seed and N, each K from 0 to N - 1 exactly once, each with
/// exactly the cells the assignment gives it and every result of each
/// cell. Anything else is one line naming the file, and nothing merged.
pub fn merge(dirs: &[PathBuf]) -> Result<Merged, FlagError> {
    let files = shard_files(dirs)?;
    let partials: Vec<(PathBuf, Partial)> = files
        .into_iter()
        .map(|p| read(&p).map(|partial| (p, partial)))
        .collect::<Result<_, _>>()?;
    // The reference is what most files say (the first of them on a tie),
    // so that the file named is the odd one out.
    let key = |p: &Partial| {
        (
            p.results.command(),
            p.seed,
            p.scenario_sha256.clone(),
            p.scenario.clone(),
            p.shard.n,
        )
    };
    let mut counts: Vec<(usize, usize)> = Vec::new();
    for (i, (_, p)) in partials.iter().enumerate() {
        match counts
            .iter_mut()
            .find(|(j, _)| key(&partials[*j].1) == key(p))
        {
            Some((_, c)) => *c += 1,
            None => counts.push((i, 1)),
        }
    }
    let best = counts.iter().map(|&(_, c)| c).max().unwrap_or(0);
    let (reference_index, _) = *counts
        .iter()
        .find(|&&(_, c)| c == best)
        .expect("at least one file");
    let (reference_path, reference) = &partials[reference_index];
    for (path, p) in &partials {
        let r = reference;
        if p.results.command() != r.results.command() {
            return Err(bad(
                path,
                format!(
                    "a shard of `scenario {}`, but {} is of `scenario {}`",
                    p.results.command().name(),
                    reference_path.display(),
                    r.results.command().name()
                ),
            ));
        }
        if p.seed != r.seed {
            return Err(bad(
                path,
                format!(
                    "a shard of seed {}, but {} is of seed {}",
                    p.seed,
                    reference_path.display(),
                    r.seed
                ),
            ));
        }
        if p.scenario_sha256 != r.scenario_sha256 || p.scenario != r.scenario {
            return Err(bad(
                path,
                format!(
                    "a shard of another scenario ({} of {}, SHA-256 {}), not {}'s ({} of {}, {})",
                    p.scenario,
                    p.scenario_file.display(),
                    &p.scenario_sha256[..12.min(p.scenario_sha256.len())],
                    reference_path.display(),
                    r.scenario,
                    r.scenario_file.display(),
                    &r.scenario_sha256[..12.min(r.scenario_sha256.len())]
                ),
            ));
        }
        if p.shard.n != r.shard.n {
            return Err(bad(
                path,
                format!(
                    "shard {} of N = {}, but {} is of N = {}",
                    p.shard,
                    p.shard.n,
                    reference_path.display(),
                    r.shard.n
                ),
            ));
        }
        if p.shard.k >= p.shard.n {
            return Err(bad(path, format!("shard {}: K must be below N", p.shard)));
        }
    }
    let scenario = Scenario::parse(&reference.scenario_text, &reference.scenario_file)
        .map_err(|e| bad(reference_path, format!("its scenario does not parse: {e}")))?;
    if scenario.name != reference.scenario {
        return Err(bad(
            reference_path,
            format!(
                "names its scenario \"{}\", but the scenario it carries is \"{}\"",
                reference.scenario, scenario.name
            ),
        ));
    }
    let n = reference.shard.n;
    let command = reference.results.command();
    let scenario_file = reference.scenario_file.clone();
    let mut by_k: BTreeMap<u32, PathBuf> = BTreeMap::new();
    for (path, p) in &partials {
        if let Some(other) = by_k.insert(p.shard.k, path.clone()) {
            return Err(bad(
                path,
                format!("shard {} again (also in {})", p.shard, other.display()),
            ));
        }
    }
    if let Some(k) = (0..n).find(|k| !by_k.contains_key(k)) {
        let dirs: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
        return Err(FlagError(format!(
            "{}: missing: shard {k}/{n} of {}, in none of {}",
            file_name(&scenario.name, command, Shard { k, n }),
            scenario.name,
            dirs.join(", ")
        )));
    }
    let mut run = Vec::new();
    let mut optimum = Vec::new();
    let mut bound = Vec::new();
    for (path, p) in partials {
        let expected: Vec<Cell> = shard::cells_of(&scenario, command, p.shard)
            .into_iter()
            .map(|(c, _)| c)
            .collect();
        if p.cells != expected {
            return Err(bad(
                &path,
                format!(
                    "its cells are not those of shard {} of this scenario ({} cells, expected {})",
                    p.shard,
                    p.cells.len(),
                    expected.len()
                ),
            ));
        }
        match p.results {
            Results::Run(results) => {
                let cells: Vec<Cell> = results.iter().map(|r| r.cell).collect();
                if cells != expected {
                    return Err(bad(&path, "its results are not one per cell it ran"));
                }
                if let Some((r, why)) = results
                    .iter()
                    .find_map(|r| experiment::misshapen(&scenario, r).map(|w| (r, w)))
                {
                    return Err(bad(
                        &path,
                        format!("cell (point {}, draw {}): {why}", r.cell.point, r.cell.draw),
                    ));
                }
                run.extend(results);
            }
            Results::Optimum(rows) => {
                check_tagged(&path, &scenario, &expected, &rows)?;
                optimum.extend(rows);
            }
            Results::Bound(rows) => {
                check_tagged(&path, &scenario, &expected, &rows)?;
                bound.extend(rows);
            }
        }
    }
    let results = match command {
        Command::Run => {
            run.sort_by_key(|r| r.cell);
            MergedResults::Run(run)
        }
        Command::Optimum => MergedResults::Optimum(shard::in_report_order(optimum)),
        Command::Bound => MergedResults::Bound(shard::in_report_order(bound)),
    };
    Ok(Merged {
        file: scenario_file,
        scenario,
        shards: n,
        results,
    })
}

/// A shard of `optimum` or `bound` holds one row per cell it ran and
/// belief mode, no more.
fn check_tagged<R>(
    path: &Path,
    scenario: &Scenario,
    cells: &[Cell],
    rows: &[Tagged<R>],
) -> Result<(), FlagError> {
    let mut got: Vec<(Cell, usize)> = rows.iter().map(|t| (t.cell, t.mode)).collect();
    got.sort();
    let mut expected: Vec<(Cell, usize)> = cells
        .iter()
        .flat_map(|&c| (0..scenario.beliefs.len()).map(move |m| (c, m)))
        .collect();
    expected.sort();
    if got != expected {
        return Err(bad(
            path,
            format!(
                "{} rows, expected one per cell and belief mode ({})",
                rows.len(),
                expected.len()
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::method::Method;

    /// Cells run in shards, written, read back and merged give exactly the
    /// rows of the same raw results taken whole, clocks included, for
    /// every N.
    #[test]
    fn merged_shards_give_the_rows_of_the_whole() {
        let text = "name = \"m\"\npatients = [2, 4]\nresources = 3\nconditions = 2\npathway_length = 2\nhorizon = 10\ndraws = 3\ntrials = 4\nmechanisms = [\"regret-iterative\", \"fcfs\"]\nseed = 5\n";
        let file = Path::new("m.toml");
        let scenario = Scenario::parse(text, file).expect("valid");
        let against = Method::from_name("regret-iterative").expect("known");
        let all = experiment::cells(&scenario);
        let whole = experiment::run_cells(&scenario, &all, &|_| {}).expect("runs");
        let expected = experiment::statistics(&scenario, against, &whole);
        for n in [1, 2, 3, 7] {
            let dir = tempfile::tempdir().expect("temp dir");
            for k in 0..n {
                let shard = Shard { k, n };
                let cells: Vec<Cell> = shard::cells_of(&scenario, Command::Run, shard)
                    .into_iter()
                    .map(|(c, _)| c)
                    .collect();
                let results = cells
                    .iter()
                    .map(|c| whole.iter().find(|r| r.cell == *c).expect("ran").clone())
                    .collect();
                Partial::new(file, text, &scenario, shard, cells, Results::Run(results))
                    .write(dir.path())
                    .expect("written");
            }
            let merged = merge(&[dir.path().to_path_buf()]).expect("merges");
            let MergedResults::Run(results) = merged.results else {
                panic!("a run");
            };
            assert_eq!(results, whole, "N = {n}");
            let rows = experiment::statistics(&merged.scenario, against, &results);
            assert_eq!(
                serde_json::to_string(&rows).expect("json"),
                serde_json::to_string(&expected).expect("json"),
                "N = {n}"
            );
        }
    }
}

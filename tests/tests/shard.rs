//! Sharded sweeps: `run`, `optimum` and `bound --shard K/N` on the reduced
//! setups of tests/data/, merged with `scenario merge`, give the whole
//! run's document; bad sets of shards are refused naming the file.

use crate::support::{bin, root, stderr, stdout};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const RUN: &str = "tests/data/shard-run.toml";
const OPTIMUM: &str = "tests/data/shard-optimum.toml";
const BOUND: &str = "tests/data/shard-bound.toml";

/// `scenario ARGS` with the environment `env` added (and the shard
/// variables of any outer job array removed).
fn scenario_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(bin("scenario"));
    cmd.args(args).current_dir(root());
    for var in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_MIN",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_STEP",
        "JOB_COMPLETION_INDEX",
    ] {
        cmd.env_remove(var);
    }
    cmd.envs(env.iter().copied());
    cmd.output().expect("scenario runs")
}

fn ok(args: &[&str]) -> Output {
    let out = scenario_env(args, &[]);
    assert!(
        out.status.success(),
        "scenario {args:?}: exit {:?}: {}",
        out.status,
        stderr(&out)
    );
    out
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8")
}

/// Runs every shard of `command` on `file` with N = `n` into `dir`, each
/// with a thread count of its own for `run`.
fn shards(command: &str, file: &str, n: u32, dir: &Path) {
    for k in 0..n {
        let shard = format!("{k}/{n}");
        let threads = (1 + k % 3).to_string();
        let mut args = vec![command, file, "--shard", &shard, "--out", s(dir)];
        if command == "run" {
            args.extend(["--threads", &threads]);
        }
        ok(&args);
    }
}

/// A run's JSON with its two clocks (`seconds`, `step_seconds`, measured
/// and so never the same twice) set to 0, as bytes.
fn without_clocks(doc: &[u8]) -> String {
    let mut v: Value = serde_json::from_slice(doc).expect("one JSON document");
    for row in v["results"].as_array_mut().expect("results") {
        row["seconds"] = Value::from(0);
        row["step_seconds"] = Value::from(0);
    }
    serde_json::to_string(&v).expect("json")
}

/// The CSV with its clock columns emptied.
fn csv_without_clocks(text: &str) -> String {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let clocks: Vec<usize> = header
        .iter()
        .enumerate()
        .filter(|(_, h)| matches!(**h, "seconds" | "step_seconds"))
        .map(|(i, _)| i)
        .collect();
    assert_eq!(clocks.len(), 2, "{header:?}");
    let mut out = header.join(",") + "\n";
    for line in lines {
        let cols: Vec<&str> = line
            .split(',')
            .enumerate()
            .map(|(i, c)| if clocks.contains(&i) { "" } else { c })
            .collect();
        out += &(cols.join(",") + "\n");
    }
    out
}

#[test]
fn a_sharded_run_merges_into_the_whole_runs_json_and_csv() {
    let dir = tempfile::tempdir().expect("temp dir");
    let whole_csv = dir.path().join("whole");
    let whole = ok(&[
        "run",
        RUN,
        "--json",
        "--threads",
        "2",
        "--out",
        s(&whole_csv),
    ]);
    let whole_json = without_clocks(&whole.stdout);
    let whole_csv =
        csv_without_clocks(&std::fs::read_to_string(whole_csv.join("shard-run.csv")).expect("csv"));
    for n in [1, 2, 3, 7] {
        let shard_dir = dir.path().join(format!("shards-{n}"));
        shards("run", RUN, n, &shard_dir);
        let csv_dir = dir.path().join(format!("merged-{n}"));
        let merged = ok(&["merge", s(&shard_dir), "--json", "--out", s(&csv_dir)]);
        assert_eq!(without_clocks(&merged.stdout), whole_json, "N = {n}");
        let csv = std::fs::read_to_string(csv_dir.join("shard-run.csv")).expect("merged csv");
        assert_eq!(csv_without_clocks(&csv), whole_csv, "N = {n}");
        // The merge is a function of its shards: clocks and all, and
        // wherever the shards lie.
        let again = ok(&["merge", s(&shard_dir), "--json"]);
        assert_eq!(again.stdout, merged.stdout, "N = {n}");
        // The table too, and with a reference of the user's.
        let table = ok(&["merge", s(&shard_dir), "--against", "fcfs"]);
        assert!(
            stdout(&table).contains("paired difference from fcfs"),
            "{}",
            stdout(&table)
        );
    }
}

/// Every cell in exactly one shard, whatever N: the shards' files list
/// their cells, and together they are every point x draw once.
#[test]
fn the_shards_cells_are_disjoint_and_cover_every_cell() {
    let scenario = scenario::Scenario::load(&root().join(RUN)).expect("scenario");
    let mut all: Vec<(usize, u32)> =
        scenario::sim::shard::all_cells(&scenario, scenario::sim::shard::Command::Run)
            .iter()
            .map(|c| (c.point, c.draw))
            .collect();
    all.sort();
    assert_eq!(all.len(), scenario.points().len() * scenario.draws as usize);
    let dir = tempfile::tempdir().expect("temp dir");
    for n in [1, 2, 3, 7, 30] {
        let shard_dir = dir.path().join(format!("n{n}"));
        shards("run", RUN, n, &shard_dir);
        let mut seen = Vec::new();
        for k in 0..n {
            let path = shard_dir.join(format!("shard-run.run.{k}-of-{n}.shard.json"));
            let doc: Value =
                serde_json::from_slice(&std::fs::read(&path).expect("shard file")).expect("json");
            assert_eq!(doc["shard"]["k"], k);
            for c in doc["cells"].as_array().expect("cells") {
                seen.push((
                    c["point"].as_u64().expect("point") as usize,
                    c["draw"].as_u64().expect("draw") as u32,
                ));
            }
        }
        seen.sort();
        assert_eq!(seen, all, "N = {n}: disjoint and covering");
    }
}

#[test]
fn sharded_optimum_and_bound_merge_into_their_whole_documents() {
    let dir = tempfile::tempdir().expect("temp dir");
    for (command, file) in [("optimum", OPTIMUM), ("bound", BOUND)] {
        let json = ok(&[command, file, "--json"]).stdout;
        let table = ok(&[command, file]).stdout;
        for n in [1, 2, 3, 7] {
            let shard_dir = dir.path().join(format!("{command}-{n}"));
            shards(command, file, n, &shard_dir);
            let merged = ok(&["merge", s(&shard_dir), "--json"]).stdout;
            assert_eq!(
                String::from_utf8_lossy(&merged),
                String::from_utf8_lossy(&json),
                "{command} N = {n}"
            );
            let merged_table = ok(&["merge", s(&shard_dir)]).stdout;
            assert_eq!(merged_table, table, "{command} N = {n}");
        }
    }
}

/// The shards of `RUN` with N = 3 in a fresh directory.
fn three_shards(root_dir: &Path, name: &str) -> PathBuf {
    let d = root_dir.join(name);
    shards("run", RUN, 3, &d);
    d
}

/// `scenario merge DIRS` fails with exit 2 and one line naming `names`.
fn refused(dirs: &[&Path], names: &str, why: &str) {
    let mut args = vec!["merge"];
    args.extend(dirs.iter().map(|d| s(d)));
    let out = scenario_env(&args, &[]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{why}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{why}: one line: {err}");
    assert!(err.contains(names), "{why}: names {names}: {err}");
    assert!(out.stdout.is_empty(), "{why}: nothing merged");
}

#[test]
fn bad_sets_of_shards_are_refused_naming_the_file() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let base = three_shards(tmp.path(), "base");
    let file = |d: &Path, k: u32| d.join(format!("shard-run.run.{k}-of-3.shard.json"));
    let copy_of = |name: &str, ks: &[u32]| {
        let d = tmp.path().join(name);
        std::fs::create_dir_all(&d).expect("dir");
        for &k in ks {
            std::fs::copy(file(&base, k), file(&d, k)).expect("copy");
        }
        d
    };

    // A shard missing.
    let missing = copy_of("missing", &[0, 2]);
    refused(&[&missing], "shard-run.run.1-of-3.shard.json", "missing");

    // A shard twice.
    let twice = copy_of("twice", &[1]);
    refused(&[&base, &twice], s(&file(&twice, 1)), "twice");

    // A shard of another scenario: the same name, one more trial.
    let text = std::fs::read_to_string(root().join(RUN)).expect("scenario");
    let write_variant = |name: &str, from: &str, to: &str| {
        let d = tmp.path().join(name);
        std::fs::create_dir_all(&d).expect("dir");
        let f = d.join("shard-run.toml");
        assert!(text.contains(from));
        std::fs::write(&f, text.replace(from, to)).expect("write");
        let out = d.join("shards");
        ok(&["run", s(&f), "--shard", "1/3", "--out", s(&out)]);
        let mixed = copy_of(&format!("{name}-mixed"), &[0, 2]);
        std::fs::copy(file(&out, 1), file(&mixed, 1)).expect("copy");
        mixed
    };
    let other = write_variant("other", "trials = 6", "trials = 7");
    refused(&[&other], s(&file(&other, 1)), "another scenario");

    // A shard of another seed.
    let seed = write_variant("seed", "seed = 20260", "seed = 20261");
    refused(&[&seed], s(&file(&seed, 1)), "another seed");
    let out = scenario_env(&["merge", s(&seed)], &[]);
    assert!(stderr(&out).contains("seed 20261"), "{}", stderr(&out));

    // A torn file: cut short, as by a full disk or a copy killed midway.
    let torn = copy_of("torn", &[0, 1, 2]);
    let bytes = std::fs::read(file(&torn, 2)).expect("read");
    std::fs::write(file(&torn, 2), &bytes[..bytes.len() / 2]).expect("cut");
    refused(&[&torn], s(&file(&torn, 2)), "torn");

    // The whole set merges.
    ok(&["merge", s(&base), "--json"]);
}

/// `--shard slurm` and `--shard k8s` give the shard the job's index says,
/// the very file `--shard K/N` writes; a missing or bad variable is one
/// line naming it and its value, exit 2.
#[test]
fn the_clusters_index_gives_the_shard() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let given = tmp.path().join("given");
    ok(&["optimum", OPTIMUM, "--shard", "2/4", "--out", s(&given)]);
    let name = "shard-optimum.optimum.2-of-4.shard.json";
    let expected = std::fs::read(given.join(name)).expect("given");
    let slurm = tmp.path().join("slurm");
    // An array from 1 to 4: the task with ID 3 is the third, K = 2.
    let out = scenario_env(
        &["optimum", OPTIMUM, "--shard", "slurm", "--out", s(&slurm)],
        &[
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(std::fs::read(slurm.join(name)).expect("slurm"), expected);
    let k8s = tmp.path().join("k8s");
    let out = scenario_env(
        &[
            "optimum",
            OPTIMUM,
            "--shard",
            "k8s",
            "--shards",
            "4",
            "--out",
            s(&k8s),
        ],
        &[("JOB_COMPLETION_INDEX", "2")],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(std::fs::read(k8s.join(name)).expect("k8s"), expected);

    for (args, env, needle) in [
        (
            vec!["--shard", "slurm"],
            vec![("SLURM_ARRAY_TASK_COUNT", "4")],
            "SLURM_ARRAY_TASK_ID is not set",
        ),
        (
            vec!["--shard", "slurm"],
            vec![
                ("SLURM_ARRAY_TASK_ID", "two"),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
            ],
            "SLURM_ARRAY_TASK_ID=\"two\"",
        ),
        (
            vec!["--shard", "slurm"],
            vec![
                ("SLURM_ARRAY_TASK_ID", "9"),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
            ],
            "SLURM_ARRAY_TASK_ID=9",
        ),
        (
            vec!["--shard", "k8s", "--shards", "4"],
            vec![],
            "JOB_COMPLETION_INDEX is not set",
        ),
        (
            vec!["--shard", "k8s", "--shards", "4"],
            vec![("JOB_COMPLETION_INDEX", "4")],
            "JOB_COMPLETION_INDEX=4",
        ),
        (vec!["--shard", "k8s"], vec![], "--shards N"),
        (vec!["--shard", "4/4"], vec![], "--shard 4/4"),
    ] {
        let mut all = vec!["optimum", OPTIMUM, "--out", s(tmp.path())];
        all.extend(args.iter().copied());
        let out = scenario_env(&all, &env);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {needle}: {err}");
    }
}

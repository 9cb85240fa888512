use crate::support::{json, scenario, scenario_file, stderr, stdout, SMALL};
use serde_json::Value;

const MECHANISMS: [&str; 5] = [
    "regret-iterative",
    "regret-single",
    "value-iterative",
    "fcfs",
    "sickest-first",
];

fn temp() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

#[test]
fn run_json_is_one_document_with_a_row_per_size_and_mechanism() {
    let dir = temp();
    let file = scenario_file(&dir, "small.toml", SMALL);
    let out_dir = dir.path().join("out");
    let out = scenario(&[
        "run",
        file.to_str().expect("utf-8"),
        "--json",
        "--out",
        out_dir.to_str().expect("utf-8"),
    ]);
    let doc = json(&out);
    assert_eq!(doc["scenario"], "small");
    let rows = doc["results"].as_array().expect("results");
    assert_eq!(rows.len(), 2 * MECHANISMS.len());
    for (i, row) in rows.iter().enumerate() {
        let n = if i < MECHANISMS.len() { 2 } else { 4 };
        assert_eq!(row["patients"], n);
        assert_eq!(row["mechanism"], MECHANISMS[i % MECHANISMS.len()]);
        assert_eq!(row["draws"], 3);
        assert_eq!(row["trials"], 5);
        for key in ["mean", "std", "seconds"] {
            let v = row[key]
                .as_f64()
                .unwrap_or_else(|| panic!("{key} in {row}"));
            assert!(v.is_finite());
        }
        assert!(row["std"].as_f64().expect("std") >= 0.0);
    }
    let csv = std::fs::read_to_string(out_dir.join("small.csv")).expect("csv written");
    let lines: Vec<_> = csv.lines().collect();
    assert_eq!(lines.len(), 1 + rows.len());
    assert!(lines[0].starts_with("patients,"));
    assert!(lines[1].starts_with("2,4,4,20,regret-iterative,"));
}

#[test]
fn run_is_bit_identical_across_thread_counts() {
    let dir = temp();
    let file = scenario_file(&dir, "small.toml", SMALL);
    let f = file.to_str().expect("utf-8");
    let strip = |v: Value| -> Vec<String> {
        v["results"]
            .as_array()
            .expect("results")
            .iter()
            .map(|r| {
                let fields = ["mean", "std", "diff", "diff_low", "diff_high"];
                fields.map(|k| r[k].to_string()).join(" ")
            })
            .collect()
    };
    let one = strip(json(&scenario(&["run", f, "--json", "--threads", "1"])));
    let two = strip(json(&scenario(&["run", f, "--json", "--threads", "2"])));
    assert_eq!(one, two);
}

#[test]
fn run_prints_a_table() {
    let dir = temp();
    let file = scenario_file(&dir, "small.toml", SMALL);
    let out = scenario(&["run", file.to_str().expect("utf-8")]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    for m in MECHANISMS {
        assert!(text.contains(m), "{text}");
    }
    assert!(text.contains('±'));
}

/// `--against` picks the reference of the paired columns and changes
/// nothing else; swapping method and reference negates the interval.
#[test]
fn run_against_picks_the_reference_of_the_paired_differences() {
    let dir = temp();
    let file = scenario_file(&dir, "small.toml", SMALL);
    let f = file.to_str().expect("utf-8");
    let rows = |args: &[&str]| -> Vec<Value> {
        let mut all = vec!["run", f, "--json"];
        all.extend_from_slice(args);
        json(&scenario(&all))["results"]
            .as_array()
            .expect("results")
            .clone()
    };
    let by_default = rows(&[]);
    let against_fcfs = rows(&["--against", "fcfs"]);
    let num = |r: &Value, k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{k} in {r}"));
    for (d, a) in by_default.iter().zip(&against_fcfs) {
        assert_eq!(d["against"], "regret-iterative");
        assert_eq!(a["against"], "fcfs");
        assert_eq!((&d["mean"], &d["std"]), (&a["mean"], &a["std"]));
        for (row, reference) in [(d, "regret-iterative"), (a, "fcfs")] {
            assert_eq!(row["diff_trials"], 5, "{row}");
            let (diff, low, high) = (
                num(row, "diff"),
                num(row, "diff_low"),
                num(row, "diff_high"),
            );
            if row["mechanism"] == reference {
                assert_eq!((diff, low, high), (0.0, 0.0, 0.0), "{row}");
            } else {
                assert!(low <= high, "{row}");
            }
        }
    }
    // Each point's fcfs row against regret-iterative, and its
    // regret-iterative row against fcfs.
    let fcfs_vs_ri: Vec<_> = by_default
        .iter()
        .filter(|r| r["mechanism"] == "fcfs")
        .collect();
    let ri_vs_fcfs: Vec<_> = against_fcfs
        .iter()
        .filter(|r| r["mechanism"] == "regret-iterative")
        .collect();
    assert_eq!(fcfs_vs_ri.len(), 2);
    for (x, y) in fcfs_vs_ri.iter().zip(&ri_vs_fcfs) {
        assert_eq!(num(x, "diff"), -num(y, "diff"));
        assert_eq!(num(x, "diff_low"), -num(y, "diff_high"));
        assert_eq!(num(x, "diff_high"), -num(y, "diff_low"));
    }
    let out_dir = dir.path().join("out");
    let out = scenario(&[
        "run",
        f,
        "--against",
        "fcfs",
        "--out",
        out_dir.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("paired difference from fcfs"),
        "{}",
        stdout(&out)
    );
    let csv = std::fs::read_to_string(out_dir.join("small.csv")).expect("csv written");
    let mut lines = csv.lines();
    assert!(lines
        .next()
        .expect("header")
        .ends_with(",step_seconds,against,diff,diff_low,diff_high,diff_trials,beliefs"));
    assert!(lines.all(|l| l.split(',').nth(12) == Some("fcfs")), "{csv}");
}

/// Without `regret-iterative` and without `--against`, the first method
/// listed is the reference, and stderr says so.
#[test]
fn run_without_the_default_reference_falls_back_to_the_first_method() {
    let dir = temp();
    let text = SMALL.replace(
        r#"["regret-iterative", "regret-single", "value-iterative", "fcfs", "sickest-first"]"#,
        r#"["fcfs", "sickest-first"]"#,
    );
    let file = scenario_file(&dir, "heuristics.toml", &text);
    let out = scenario(&["run", file.to_str().expect("utf-8"), "--json"]);
    let doc = json(&out);
    for row in doc["results"].as_array().expect("results") {
        assert_eq!(row["against"], "fcfs", "{row}");
    }
    let err = stderr(&out);
    assert!(
        err.contains("regret-iterative") && err.contains("fcfs") && err.contains("--against"),
        "{err}"
    );
}

#[test]
fn run_draws_the_paired_figure() {
    let dir = temp();
    let file = scenario_file(&dir, "small.toml", SMALL);
    let svg = dir.path().join("paired.svg");
    let out = scenario(&[
        "run",
        file.to_str().expect("utf-8"),
        "--plot-paired",
        svg.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = std::fs::read_to_string(&svg).expect("svg written");
    assert!(text.contains("<svg") && text.contains("fcfs"), "{text}");
    assert!(text.contains("paired difference from regret-iterative"));
    let bad = scenario(&[
        "run",
        file.to_str().expect("utf-8"),
        "--plot-paired",
        "paired.gif",
    ]);
    check_error(&bad, &["--plot-paired", "paired.gif"]);
}

#[test]
fn simulate_json_lists_rewards_and_allocations() {
    let dir = temp();
    let file = scenario_file(&dir, "small.toml", SMALL);
    for m in MECHANISMS {
        let doc = json(&scenario(&[
            "simulate",
            file.to_str().expect("utf-8"),
            "--patients",
            "4",
            "--mechanism",
            m,
            "--draw",
            "1",
            "--trial",
            "2",
            "--json",
        ]));
        assert_eq!(doc["patients"], 4);
        assert_eq!(doc["mechanism"], m);
        assert_eq!(doc["draw"], 1);
        assert_eq!(doc["trial"], 2);
        let rewards = doc["rewards"].as_array().expect("rewards");
        assert_eq!(rewards.len(), 4);
        let allocations = doc["allocations"].as_array().expect("allocations");
        for a in allocations {
            let a = a.as_array().expect("triple");
            assert_eq!(a.len(), 3);
            assert!(a[0].as_u64().expect("step") < 40);
            assert!(a[1].as_u64().expect("patient") < 4);
            assert!(a[2].as_u64().expect("resource") < 4);
        }
        // Each patient gets at most its 4 pathway resources.
        for p in 0..4 {
            let n = allocations.iter().filter(|a| a[1] == p).count();
            assert!(n <= 4);
        }
    }
}

#[test]
fn simulate_is_deterministic() {
    let dir = temp();
    let file = scenario_file(&dir, "small.toml", SMALL);
    let args = [
        "simulate",
        file.to_str().expect("utf-8"),
        "--patients",
        "4",
        "--mechanism",
        "regret-iterative",
        "--draw",
        "0",
        "--trial",
        "0",
        "--json",
    ];
    assert_eq!(stdout(&scenario(&args)), stdout(&scenario(&args)));
}

/// How many text elements of an SVG that `plotters` wrote read exactly
/// `label` (it writes each text on a line of its own).
fn svg_texts(svg: &str, label: &str) -> usize {
    svg.matches(&format!(">\n{label}\n</text>")).count()
}

/// `simulate --plot`: the ward timeline has a row per patient and a bar
/// labelled with its resource per grant of the trial, its title is the
/// text's first line, and the text and the JSON are what they are without
/// the figure.
#[test]
fn simulate_plot_draws_the_ward_timeline() {
    let dir = temp();
    let file = scenario_file(&dir, "small.toml", SMALL);
    let trial = [
        "simulate",
        file.to_str().expect("utf-8"),
        "--patients",
        "4",
        "--mechanism",
        "regret-iterative",
        "--draw",
        "1",
        "--trial",
        "2",
    ];
    let with = |extra: &[&str]| {
        let args: Vec<&str> = trial.iter().chain(extra).copied().collect();
        scenario(&args)
    };
    let plain = with(&[]);
    assert!(plain.status.success(), "{}", stderr(&plain));
    let svg = dir.path().join("timeline.svg");
    let svg_arg = svg.to_str().expect("utf-8");
    let drawn = with(&["--plot", svg_arg]);
    assert!(drawn.status.success(), "{}", stderr(&drawn));
    assert_eq!(stdout(&drawn), stdout(&plain), "--plot changed the text");
    assert_eq!(drawn.stdout, plain.stdout);
    let figure = std::fs::read_to_string(&svg).expect("svg written");
    assert!(figure.starts_with("<svg"), "{figure}");
    for p in 0..4 {
        assert_eq!(
            svg_texts(&figure, &format!("patient {p}")),
            1,
            "patient {p}"
        );
    }
    assert_eq!(
        figure.matches(">\npatient ").count(),
        4,
        "one row label each"
    );
    let title = stdout(&plain)
        .lines()
        .next()
        .expect("a first line")
        .to_string();
    assert_eq!(svg_texts(&figure, &title), 1, "{title}");
    for word in ["Healthy", "Sick", "Critical", "arrival", "discharge"] {
        assert!(figure.contains(word), "the legend lacks {word}");
    }
    // Every grant of the trial, and nothing else, is a bar labelled with
    // its resource.
    let json_plain = with(&["--json"]);
    let doc = json(&json_plain);
    let allocations = doc["allocations"].as_array().expect("allocations");
    assert!(
        !allocations.is_empty(),
        "a trial with no grant proves nothing"
    );
    for r in 0..4u64 {
        let grants = allocations.iter().filter(|a| a[2] == r).count();
        assert_eq!(svg_texts(&figure, &format!("r{r}")), grants, "r{r}");
    }
    // With --json, still exactly the JSON.
    std::fs::remove_file(&svg).expect("remove");
    let json_drawn = with(&["--json", "--plot", svg_arg]);
    assert!(json_drawn.status.success(), "{}", stderr(&json_drawn));
    assert_eq!(json_drawn.stdout, json_plain.stdout);
    assert!(svg.exists(), "--json --plot draws the figure too");
    let png = dir.path().join("timeline.png");
    let png_drawn = with(&["--plot", png.to_str().expect("utf-8")]);
    assert!(png_drawn.status.success(), "{}", stderr(&png_drawn));
    assert_eq!(png_drawn.stdout, plain.stdout);
    let bytes = std::fs::read(&png).expect("png written");
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "not a PNG");
    // Any other extension is refused before the trial runs.
    let txt = dir.path().join("timeline.txt");
    let refused = with(&["--plot", txt.to_str().expect("utf-8")]);
    check_error(&refused, &["--plot", "timeline.txt", ".svg or .png"]);
    assert!(!txt.exists(), "a refused figure is not written");
}

#[test]
fn inspect_json_lists_every_reachable_state() {
    let dir = temp();
    let file = scenario_file(&dir, "small.toml", SMALL);
    let doc = json(&scenario(&[
        "inspect",
        file.to_str().expect("utf-8"),
        "--patients",
        "2",
        "--draw",
        "0",
        "--patient",
        "1",
        "--json",
    ]));
    assert_eq!(doc["horizon"], 20);
    let pathway = doc["pathway"].as_array().expect("pathway");
    assert_eq!(pathway.len(), 4);
    let c = doc["criticality"].as_f64().expect("criticality");
    assert!((1.0..=2.0).contains(&c));
    for key in ["all_had", "all_had_or_have", "all_need", "partial"] {
        let w = doc["health_model"][key].as_array().expect(key);
        let sum: f64 = w.iter().map(|x| x.as_f64().expect("weight")).sum();
        assert!((sum - 1.0).abs() < 1e-9, "{key}");
    }
    for h in ["healthy", "sick", "critical"] {
        for case in ["first", "next"] {
            let p = doc["obtention"][h][case].as_f64().expect("p");
            assert!((0.0..=1.0).contains(&p));
        }
    }
    let states = doc["states"].as_array().expect("states");
    // K = 4: at t the reachable (had, have) are (0,0) and every state with
    // had + 1 <= t, had < 4 for have = 1: t = 0: 1, t = 1: 2, t = 2: 4,
    // t = 3: 6, t = 4: 8, t >= 5: 9.
    let per_t = |t: u64| match t {
        0 => 1,
        1 => 2,
        2 => 4,
        3 => 6,
        4 => 8,
        _ => 9,
    };
    let expected: u64 = (0..20).map(|t| 3 * per_t(t)).sum();
    assert_eq!(states.len() as u64, expected);
    for s in states {
        let had = s["had"].as_u64().expect("had");
        let have = s["have"].as_u64().expect("have");
        let eligible = had + have < 4;
        let discharge = s["health"] == "healthy" && had == 4;
        assert_eq!(s["regret"].is_null(), !eligible || discharge, "{s}");
        assert_eq!(s["bid_value"].is_null(), !eligible || discharge, "{s}");
        if let (Some(r), Some(q)) = (s["regret"].as_f64(), s["bid_value"].as_f64()) {
            assert!(r.is_finite() && q.is_finite());
        }
        if discharge {
            assert_eq!(s["value"], 0.0);
        }
        // At the last step nothing more can be gained by a resource.
        if s["t"] == 19 && eligible {
            assert_eq!(s["regret"], 0.0);
        }
    }
}

#[test]
fn allocate_reproduces_the_papers_worked_examples() {
    for (file, total) in [
        ("examples/worst-case.json", 22.0),
        ("examples/average-case.json", 26.0),
    ] {
        let doc = json(&scenario(&[
            "allocate",
            "--mechanism",
            "regret-iterative",
            file,
            "--json",
        ]));
        assert_eq!(doc["total"].as_f64(), Some(total), "{file}");
        assert_eq!(doc["assignment"].as_array().expect("assignment").len(), 4);
        let out = scenario(&["allocate", "--mechanism", "regret-iterative", file]);
        assert!(
            stdout(&out).contains(&format!("total {total}")),
            "{}",
            stdout(&out)
        );
    }
}

/// Each bad input, and the words its one-line error must hold.
#[test]
fn bad_input_gets_one_line_naming_the_file_field_and_value_and_exit_2() {
    let dir = temp();
    let good = SMALL.to_string();
    let bad_files: &[(&str, String, &[&str])] = &[
        (
            "unknown-key.toml",
            good.replace("seed = 5", "seed = 5\nspeed = 3"),
            &["unknown-key.toml", "`speed`"],
        ),
        (
            "wrong-type.toml",
            good.replace("draws = 3", "draws = \"3\""),
            &["wrong-type.toml", "`draws`", "\"3\""],
        ),
        (
            "zero-count.toml",
            good.replace("trials = 5", "trials = 0"),
            &["`trials`", "0"],
        ),
        (
            "negative.toml",
            good.replace("draws = 3", "draws = -2"),
            &["`draws`", "-2"],
        ),
        (
            "k-over-m.toml",
            good.replace("pathway_length = 4", "pathway_length = 6"),
            &["`pathway_length`", "6", "resources = 4"],
        ),
        (
            "zero-horizon.toml",
            good.replace("horizon = \"10N\"", "horizon = 0"),
            &["`horizon`", "0"],
        ),
        (
            "mechanism.toml",
            good.replace("\"fcfs\"", "\"fifo\""),
            &["`mechanisms`", "\"fifo\""],
        ),
        (
            "rate-twice.toml",
            format!("{good}\n[arrivals]\nrate = [0.25, 0.8, 0.8]\n"),
            &[
                "rate-twice.toml",
                "`arrivals.rate`",
                "entry 2",
                "0.8 is listed twice",
            ],
        ),
        (
            "rate-empty.toml",
            format!("{good}\n[arrivals]\nrate = []\n"),
            &["rate-empty.toml", "`arrivals.rate`", "empty list"],
        ),
        (
            "rate-zero.toml",
            format!("{good}\n[arrivals]\nrate = [0.5, 0]\n"),
            &["rate-zero.toml", "`arrivals.rate`", "entry 1", "found 0"],
        ),
        (
            "rate-steps.toml",
            format!("{good}\n[arrivals]\nrate = [0.5, 1]\nsteps = [0, 1, 2, 3]\n"),
            &[
                "rate-steps.toml",
                "`arrivals`",
                "not both",
                "rate = [0.5, 1]",
            ],
        ),
    ];
    for (name, text, words) in bad_files {
        let file = scenario_file(&dir, name, text);
        let out = scenario(&["run", file.to_str().expect("utf-8"), "--json"]);
        check_error(&out, words);
    }
    let bad_bids: &[(&str, &str, &[&str])] = &[
        (
            "ragged.json",
            r#"{"bids": [[1, 2, 3], [4, 5]]}"#,
            &["ragged.json", "`bids[1]`", "2 columns"],
        ),
        (
            "nan.json",
            r#"{"bids": [[1, NaN], [4, 5]]}"#,
            &["nan.json", "`bids[0][1]`", "NaN"],
        ),
    ];
    for (name, text, words) in bad_bids {
        let file = scenario_file(&dir, name, text);
        let out = scenario(&[
            "allocate",
            "--mechanism",
            "regret-iterative",
            file.to_str().expect("utf-8"),
        ]);
        check_error(&out, words);
    }
    let file = scenario_file(&dir, "small.toml", SMALL);
    let f = file.to_str().expect("utf-8");
    let bad_flags: &[(&[&str], &[&str])] = &[
        (
            &[
                "simulate",
                f,
                "--patients",
                "2",
                "--mechanism",
                "lottery",
                "--draw",
                "0",
                "--trial",
                "0",
            ],
            &["--mechanism", "\"lottery\""],
        ),
        (
            &[
                "simulate",
                f,
                "--patients",
                "2",
                "--mechanism",
                "fcfs",
                "--draw",
                "9",
                "--trial",
                "0",
            ],
            &["--draw", "9"],
        ),
        (
            &[
                "simulate",
                f,
                "--patients",
                "0",
                "--mechanism",
                "fcfs",
                "--draw",
                "0",
                "--trial",
                "0",
            ],
            &["--patients", "0"],
        ),
        (
            &[
                "inspect",
                f,
                "--patients",
                "2",
                "--draw",
                "0",
                "--patient",
                "2",
            ],
            &["--patient", "2"],
        ),
        (&["run", "no-such-file.toml"], &["no-such-file.toml"]),
        (
            &["run", f, "--against", "lottery"],
            &["--against", "\"lottery\""],
        ),
        (
            &["run", f, "--against", "regret-matching"],
            &["--against", "\"regret-matching\"", "small.toml"],
        ),
        (
            &[
                "simulate",
                f,
                "--patients",
                "2",
                "--mechanism",
                "fcfs",
                "--draw",
                "0",
                "--trial",
                "0",
                "--beliefs",
                "guessed",
            ],
            &["--beliefs", "guessed", "paper, learned, calibrated"],
        ),
        (
            &["optimum", f, "--plot", "figure.gif"],
            &["--plot", "figure.gif", ".svg or .png"],
        ),
    ];
    for (args, words) in bad_flags {
        check_error(&scenario(args), words);
    }
}

fn check_error(out: &std::process::Output, words: &[&str]) {
    let err = stderr(out);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    for w in words {
        assert!(err.contains(w), "{err:?} lacks {w:?}");
    }
    assert!(out.stdout.is_empty(), "nothing on stdout: {}", stdout(out));
}

#[test]
fn regret_matching_finds_the_worked_examples_optima() {
    for (file, total) in [
        ("examples/worst-case.json", 25.0),
        ("examples/average-case.json", 28.0),
    ] {
        let doc = json(&scenario(&[
            "allocate",
            "--mechanism",
            "regret-matching",
            file,
            "--json",
        ]));
        assert_eq!(doc["total"].as_f64(), Some(total), "{file}");
    }
    check_error(
        &scenario(&["allocate", "--mechanism", "uct", "examples/worst-case.json"]),
        &["--mechanism", "uct"],
    );
}

const TINY_UCT: &str = r#"
name = "tiny"
patients = [2]
resources = 4
conditions = 4
pathway_length = 4
horizon = 8
draws = 2
trials = 3
mechanisms = ["regret-iterative", "fcfs", "regret-matching", "uct"]
seed = 9

[uct]
rollouts = 300
exploration = 1.0
"#;

#[test]
fn optimum_json_bounds_every_mechanism() {
    let dir = temp();
    let file = scenario_file(&dir, "tiny.toml", TINY_UCT);
    let doc = json(&scenario(&[
        "optimum",
        file.to_str().expect("utf-8"),
        "--json",
    ]));
    let results = doc["results"].as_array().expect("results");
    assert_eq!(results.len(), 2);
    for (d, r) in results.iter().enumerate() {
        assert_eq!(r["patients"], 2);
        assert_eq!(r["draw"], d);
        let opt = r["optimal"].as_f64().expect("optimal");
        let mechs = r["mechanisms"].as_object().expect("mechanisms");
        // UCT's policy is randomised and is not evaluated exactly.
        assert_eq!(
            mechs.keys().map(String::as_str).collect::<Vec<_>>(),
            vec!["fcfs", "regret-iterative", "regret-matching"]
        );
        for (m, v) in mechs {
            assert!(v.as_f64().expect("value") <= opt + 1e-9, "{m}");
        }
    }
    let table = scenario(&["optimum", file.to_str().expect("utf-8")]);
    assert!(stdout(&table).contains("gap"), "{}", stdout(&table));
}

/// `scenario bound`: per size and draw the Lagrangian bound, at least the
/// exact optimum of the same draw, with every bid mechanism's gap to it
/// (UCT is not listed); the table names the bound; a bad file is one line.
#[test]
fn bound_is_at_least_the_optimum_and_gives_each_mechanisms_gap() {
    let dir = temp();
    let file = scenario_file(&dir, "tiny.toml", TINY_UCT);
    let f = file.to_str().expect("utf-8");
    let bound = json(&scenario(&["bound", f, "--json"]));
    let optimum = json(&scenario(&["optimum", f, "--json"]));
    let results = bound["results"].as_array().expect("results");
    assert_eq!(results.len(), 2);
    for (d, (r, o)) in results
        .iter()
        .zip(optimum["results"].as_array().expect("results"))
        .enumerate()
    {
        assert_eq!(
            (r["patients"].as_u64(), r["draw"].as_u64()),
            (Some(2), Some(d as u64))
        );
        let b = r["bound"].as_f64().expect("bound");
        let opt = o["optimal"].as_f64().expect("optimal");
        assert!(
            b >= opt - 1e-9,
            "draw {d}: bound {b} below the optimum {opt}"
        );
        assert!(b <= r["unpriced"].as_f64().expect("unpriced") + 1e-12);
        assert!(r["iterations"].as_u64().expect("iterations") >= 1);
        let mechs = r["mechanisms"].as_object().expect("mechanisms");
        assert_eq!(
            mechs.keys().map(String::as_str).collect::<Vec<_>>(),
            vec!["fcfs", "regret-iterative", "regret-matching"]
        );
        for (m, v) in mechs {
            let gap = r["gaps"][m].as_f64().expect("gap");
            assert!(
                (gap - (b - v.as_f64().expect("value"))).abs() < 1e-12,
                "{m}"
            );
        }
    }
    let fig = dir.path().join("bound.svg");
    let table = stdout(&scenario(&[
        "bound",
        f,
        "--plot",
        fig.to_str().expect("utf-8"),
    ]));
    assert!(table.contains("Lagrangian upper bound"), "{table}");
    let svg = std::fs::read_to_string(&fig).expect("the figure");
    assert!(svg.contains("Lagrangian bound") && svg.contains("regret-iterative"));
    let missing = dir.path().join("missing.toml");
    check_error(
        &scenario(&["bound", missing.to_str().expect("utf-8")]),
        &["missing.toml"],
    );
}

/// Every belief mode beside the optimum. The modes share the
/// draws (one optimum per draw), the stationary ones are exact, the learned
/// one a Monte Carlo mean with its standard error, and the heuristics read
/// no belief (the same exact value in every mode).
#[test]
fn optimum_reports_every_belief_mode_beside_the_optimum() {
    let dir = temp();
    let text = TINY_UCT.replace(
        "seed = 9",
        "seed = 9\nbeliefs = [\"paper\", \"calibrated\", \"learned\"]",
    );
    let file = scenario_file(&dir, "modes.toml", &text);
    let f = file.to_str().expect("utf-8");
    let fig = dir.path().join("optimum.svg");
    let doc = json(&scenario(&[
        "optimum",
        f,
        "--json",
        "--plot",
        fig.to_str().expect("utf-8"),
    ]));
    let results = doc["results"].as_array().expect("results");
    assert_eq!(results.len(), 6);
    let modes: Vec<&str> = results
        .iter()
        .map(|r| r["beliefs"].as_str().expect("mode"))
        .collect();
    assert_eq!(
        modes,
        [
            "paper",
            "paper",
            "calibrated",
            "calibrated",
            "learned",
            "learned"
        ]
    );
    for r in results {
        let same_draw = &results[r["draw"].as_u64().expect("draw") as usize];
        assert_eq!(r["optimal"], same_draw["optimal"], "one optimum per draw");
        assert_eq!(r["mechanisms"]["fcfs"], same_draw["mechanisms"]["fcfs"]);
        let learned = r["beliefs"] == "learned";
        assert_eq!(r["method"], if learned { "monte-carlo" } else { "exact" });
        let errors = r["standard_errors"].as_object().expect("errors");
        if learned {
            let e = &errors["regret-iterative"];
            assert!(
                e["error"].as_f64().expect("error") < 0.02 * 2f64.sqrt(),
                "{e}"
            );
            assert!(e["trials"].as_u64().expect("trials") >= 1000);
            assert!(!errors.contains_key("fcfs"), "fcfs is exact in every mode");
        } else {
            assert!(errors.is_empty());
            for (m, v) in r["mechanisms"].as_object().expect("mechanisms") {
                assert!(
                    v.as_f64().expect("value") <= r["optimal"].as_f64().expect("optimal") + 1e-9,
                    "{m}"
                );
            }
        }
    }
    let svg = std::fs::read_to_string(&fig).expect("figure written");
    for mode in ["paper", "calibrated", "learned"] {
        assert!(
            svg.contains(&format!("beliefs = {mode}")),
            "the figure has a panel per mode: {mode}"
        );
    }
    let table = stdout(&scenario(&["optimum", f]));
    assert!(
        table.contains("calibrated") && table.contains("±"),
        "{table}"
    );
}

/// `scenario run` sweeps the belief modes on the same draws and
/// trials, and every row (JSON and CSV) names its mode.
#[test]
fn run_sweeps_belief_modes_and_names_them_in_every_row() {
    let dir = temp();
    let text = TINY_UCT
        .replace("seed = 9", "seed = 9\nbeliefs = [\"paper\", \"learned\"]")
        .replace(", \"uct\"]", "]");
    let file = scenario_file(&dir, "run-modes.toml", &text);
    let out = dir.path().join("out");
    let doc = json(&scenario(&[
        "run",
        file.to_str().expect("utf-8"),
        "--json",
        "--out",
        out.to_str().expect("utf-8"),
    ]));
    let rows = doc["results"].as_array().expect("results");
    assert_eq!(rows.len(), 6);
    assert_eq!(rows[0]["beliefs"], "paper");
    assert_eq!(rows[3]["beliefs"], "learned");
    // fcfs reads no belief: the same mean in both modes.
    assert_eq!(rows[1]["mean"], rows[4]["mean"]);
    let csv = std::fs::read_to_string(out.join("tiny.csv")).expect("csv");
    assert!(csv.lines().next().expect("header").ends_with(",beliefs"));
    assert_eq!(csv.lines().filter(|l| l.ends_with(",learned")).count(), 3);
}

#[test]
fn uct_runs_like_every_other_mechanism() {
    let dir = temp();
    let file = scenario_file(&dir, "tiny.toml", TINY_UCT);
    let f = file.to_str().expect("utf-8");
    let doc = json(&scenario(&["run", f, "--json"]));
    let rows = doc["results"].as_array().expect("results");
    assert_eq!(rows.len(), 4);
    assert_eq!(rows[3]["mechanism"], "uct");
    let args = [
        "simulate",
        f,
        "--patients",
        "2",
        "--mechanism",
        "uct",
        "--draw",
        "1",
        "--trial",
        "2",
        "--json",
    ];
    let a = json(&scenario(&args));
    assert_eq!(a["mechanism"], "uct");
    assert_eq!(
        a,
        json(&scenario(&args)),
        "rollout budgets are deterministic"
    );
}

#[test]
fn optimum_refuses_sizes_it_cannot_solve() {
    let dir = temp();
    let file = scenario_file(
        &dir,
        "big.toml",
        &TINY_UCT.replace("patients = [2]", "patients = [7]"),
    );
    check_error(
        &scenario(&["optimum", file.to_str().expect("utf-8")]),
        &["big.toml", "N = 7", "limit"],
    );
}

/// A ward beyond the paper's runs in process (`run`, `simulate`,
/// `inspect`, UCT) and deploys, the optimum refuses its sizes over the
/// limit naming them, and `soak`, which does not run it yet, refuses it
/// with one line naming the file and the table, exit 2, before any work.
#[test]
fn wards_beyond_the_papers_run_in_process_and_are_refused_elsewhere() {
    let dir = temp();
    let text = std::fs::read_to_string(crate::support::root().join("scenarios/setup-i.toml"))
        .expect("setup-i")
        .replace(
            "patients = [2, 3, 4, 5, 6, 7, 8, 9, 10]",
            "patients = [3, 6]",
        )
        .replace("draws = 10", "draws = 2")
        .replace("trials = 100", "trials = 3");
    let file = scenario_file(&dir, "i.toml", &text);
    let f = file.to_str().expect("utf-8");
    let doc = json(&scenario(&["run", f, "--json"]));
    let rows = doc["results"].as_array().expect("results");
    assert_eq!(rows.len(), 2 * 6);
    let sim = json(&scenario(&[
        "simulate",
        f,
        "--patients",
        "6",
        "--mechanism",
        "regret-iterative",
        "--draw",
        "0",
        "--trial",
        "0",
        "--json",
    ]));
    assert!(
        sim["allocations"].as_array().is_some_and(|a| !a.is_empty()),
        "{sim}"
    );
    let inspect = json(&scenario(&[
        "inspect",
        f,
        "--patients",
        "6",
        "--draw",
        "0",
        "--patient",
        "1",
        "--json",
    ]));
    assert_eq!(
        inspect["after"].as_array().map(Vec::len),
        Some(4),
        "{inspect}"
    );
    let states = inspect["states"].as_array().expect("states");
    assert!(
        states
            .iter()
            .any(|s| s["bids"].as_array().is_some_and(|b| b.len() >= 2)),
        "a partial order gives some state two bids"
    );
    let h = "scenarios/setup-h.toml";
    let uct = json(&scenario(&[
        "simulate",
        h,
        "--patients",
        "3",
        "--mechanism",
        "uct",
        "--draw",
        "0",
        "--trial",
        "0",
        "--json",
    ]));
    assert!(
        uct["allocations"].as_array().is_some_and(|a| !a.is_empty()),
        "{uct}"
    );
    for (args, words) in [
        (
            vec!["optimum", h],
            vec![
                "setup-h.toml",
                "N = 5, K = 4, draw 0 (resource states per patient: 12, 12, 12, 12, 12)",
                "limit of 20000000 states",
            ],
        ),
        (
            vec![
                "soak",
                h,
                "--patients",
                "3",
                "--minutes",
                "1",
                "--beliefs",
                "learned",
            ],
            vec!["setup-h.toml", "[ward]", "--beliefs"],
        ),
        (
            vec!["optimum", "scenarios/setup-g.toml"],
            vec!["setup-g.toml", "N = 10, K = 4", "limit"],
        ),
    ] {
        check_error(&scenario(&args), &words);
    }
    // Deployed, the ward's copies and durations are among its public facts.
    let out = dir.path().join("d");
    let deployed = scenario(&[
        "deploy",
        h,
        "--patients",
        "3",
        "--mechanism",
        "fcfs",
        "--draw",
        "0",
        "--trial",
        "0",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert!(deployed.status.success(), "{}", stderr(&deployed));
    let ward = std::fs::read_to_string(out.join("ward.json")).expect("ward.json");
    assert!(
        ward.contains("\"copies\"") && ward.contains("\"durations\""),
        "{ward}"
    );
    assert!(!ward.contains("\"arrivals\""), "everyone at step 0: {ward}");
}

/// Setup (j), an emergency department with named conditions of different
/// lengths, runs in process; a named condition's bad order or a size flag
/// its conditions fix is one line naming the file or the flag, exit 2.
#[test]
fn named_conditions_run_in_process_and_bad_ones_name_the_field() {
    let dir = temp();
    let text = std::fs::read_to_string(crate::support::root().join("scenarios/setup-j.toml"))
        .expect("setup-j")
        .replace("patients = [10, 20, 40, 80]", "patients = [8]")
        .replace("draws = 10", "draws = 2")
        .replace("trials = 100", "trials = 3");
    let file = scenario_file(&dir, "j.toml", &text);
    let f = file.to_str().expect("utf-8");
    let doc = json(&scenario(&["run", f, "--json"]));
    let rows = doc["results"].as_array().expect("results");
    assert_eq!(rows.len(), 6);
    assert!(rows
        .iter()
        .all(|r| r["resources"] == 6 && r["pathway_length"] == 5));
    let inspect = |patient: &str| {
        json(&scenario(&[
            "inspect",
            f,
            "--patients",
            "8",
            "--draw",
            "0",
            "--patient",
            patient,
            "--json",
        ]))
    };
    let lengths: std::collections::BTreeSet<usize> = (0..8)
        .map(|p| {
            inspect(&p.to_string())["pathway"]
                .as_array()
                .map_or(0, Vec::len)
        })
        .collect();
    assert!(
        lengths.len() >= 2,
        "pathways of different lengths: {lengths:?}"
    );
    assert!(
        inspect("0")["condition"].is_string(),
        "the condition's name"
    );
    let sim = json(&scenario(&[
        "simulate",
        f,
        "--patients",
        "8",
        "--mechanism",
        "regret-iterative",
        "--draw",
        "0",
        "--trial",
        "0",
        "--json",
    ]));
    assert!(
        sim["allocations"].as_array().is_some_and(|a| !a.is_empty()),
        "{sim}"
    );
    check_error(
        &scenario(&[
            "simulate",
            f,
            "--patients",
            "8",
            "--resources",
            "4",
            "--mechanism",
            "fcfs",
            "--draw",
            "0",
            "--trial",
            "0",
        ]),
        &["--resources", "4", "[[ward.condition]]", "6"],
    );
    let cyclic = scenario_file(
        &dir,
        "cycle.toml",
        &text.replace(
            "bed = [\"specialist\"] }",
            "bed = [\"specialist\"], triage = [\"bed\"] }",
        ),
    );
    check_error(
        &scenario(&["run", cyclic.to_str().expect("utf-8")]),
        &[
            "cycle.toml",
            "`ward.condition[3].after`",
            "\"chest pain\"",
            "a cycle",
        ],
    );
}

/// `scenario optimum` on wards beyond the paper's: every mechanism's exact
/// value is at most the optimum's, for copies and durations (h) and
/// arrivals (g, at each of its swept rates, named in every result); a draw
/// over the limit is refused naming each patient's resource states, before
/// any work.
#[test]
fn optimum_runs_wards_beyond_the_papers() {
    let dir = temp();
    for (source, name, rates) in [
        ("scenarios/optimum-h.toml", "h.toml", &[][..]),
        ("scenarios/optimum-g.toml", "g.toml", &[0.25, 0.8, 2.0][..]),
    ] {
        let text = std::fs::read_to_string(crate::support::root().join(source))
            .expect("scenario")
            .replace("patients = [2, 3, 4]", "patients = [2]")
            .replace("draws = 10", "draws = 2");
        let file = scenario_file(&dir, name, &text);
        let doc = json(&scenario(&[
            "optimum",
            file.to_str().expect("utf-8"),
            "--json",
        ]));
        let results = doc["results"].as_array().expect("results");
        assert_eq!(results.len(), 2 * rates.len().max(1), "{source}");
        for (i, r) in results.iter().enumerate() {
            match rates.get(i / 2) {
                Some(&rate) => assert_eq!(r["rate"].as_f64(), Some(rate), "{source}: {r}"),
                None => assert!(r.get("rate").is_none(), "{source}: {r}"),
            }
            let opt = r["optimal"].as_f64().expect("optimal");
            let mechs = r["mechanisms"].as_object().expect("mechanisms");
            assert_eq!(mechs.len(), 6, "{source}");
            for (m, v) in mechs {
                assert!(v.as_f64().expect("value") <= opt + 1e-9, "{source} {m}");
            }
        }
    }
    let text = std::fs::read_to_string(crate::support::root().join("scenarios/optimum-h.toml"))
        .expect("optimum-h")
        .replace("patients = [2, 3, 4]", "patients = [5]");
    let file = scenario_file(&dir, "h5.toml", &text);
    check_error(
        &scenario(&["optimum", file.to_str().expect("utf-8")]),
        &[
            "h5.toml",
            "N = 5, K = 4, draw 0",
            "12, 12, 12, 12, 12",
            "60466176 states",
            "limit of 20000000 states",
        ],
    );
}

/// Setup (g) as one file sweeping the Poisson rate: every row names its
/// rate (JSON, CSV, table), each rate's rows are a single-rate file's, a
/// figure has a panel per rate, and the commands of one point take
/// `--rate` (needed here, refused without Poisson arrivals); a file
/// without Poisson arrivals prints no rate.
#[test]
fn a_swept_rate_is_in_every_row_and_a_flag_of_every_point() {
    let dir = temp();
    let text = std::fs::read_to_string(crate::support::root().join("scenarios/setup-g.toml"))
        .expect("setup-g")
        .replace("patients = [5, 10, 20, 40]", "patients = [5, 10]")
        .replace("draws = 10", "draws = 2")
        .replace("trials = 100", "trials = 3");
    assert!(text.contains("rate = [0.25, 0.8, 2.0]"), "{text}");
    let file = scenario_file(&dir, "g.toml", &text);
    let f = file.to_str().expect("utf-8");
    let near = scenario_file(
        &dir,
        "near.toml",
        &text
            .replace("name = \"setup-g\"", "name = \"near\"")
            .replace("rate = [0.25, 0.8, 2.0]", "rate = 0.8"),
    );
    let n = near.to_str().expect("utf-8");
    let out_dir = dir.path().join("out");
    let figures: Vec<String> = ["rewards.svg", "paired.svg", "time.svg"]
        .iter()
        .map(|name| dir.path().join(name).to_str().expect("utf-8").to_string())
        .collect();
    let doc = json(&scenario(&[
        "run",
        f,
        "--json",
        "--out",
        out_dir.to_str().expect("utf-8"),
        "--plot",
        &figures[0],
        "--plot-paired",
        &figures[1],
        "--plot-time",
        &figures[2],
    ]));
    let rows = doc["results"].as_array().expect("results");
    assert_eq!(rows.len(), 3 * 2 * 6);
    let rates: Vec<f64> = rows
        .iter()
        .map(|r| r["rate"].as_f64().expect("rate"))
        .collect();
    for (i, rate) in [0.25, 0.8, 2.0].into_iter().enumerate() {
        assert!(
            rates[i * 12..(i + 1) * 12].iter().all(|&r| r == rate),
            "{rates:?}"
        );
    }
    // The rows at 0.8 are the single-rate file's, but for the clocks.
    let clockless = |r: &Value| {
        let mut r = r.clone();
        for key in ["seconds", "step_seconds"] {
            r.as_object_mut().expect("row").remove(key);
        }
        r
    };
    let single = json(&scenario(&["run", n, "--json"]));
    let single: Vec<Value> = single["results"]
        .as_array()
        .expect("results")
        .iter()
        .map(clockless)
        .collect();
    let at_near: Vec<Value> = rows[12..24].iter().map(clockless).collect();
    assert_eq!(at_near, single);
    let csv = std::fs::read_to_string(out_dir.join("setup-g.csv")).expect("csv");
    let lines: Vec<&str> = csv.lines().collect();
    assert!(lines[0].ends_with(",beliefs,rate"), "{}", lines[0]);
    assert!(
        lines[1].ends_with(",paper,0.25") && lines[36].ends_with(",paper,2"),
        "{csv}"
    );
    for fig in &figures {
        let svg = std::fs::read_to_string(fig).expect("figure");
        for title in [
            "setup-g | rate = 0.25",
            "setup-g | rate = 0.8",
            "setup-g | rate = 2",
        ] {
            assert!(svg.contains(title), "{fig} lacks {title}");
        }
    }
    let table = stdout(&scenario(&["run", f]));
    assert!(
        table
            .lines()
            .nth(1)
            .is_some_and(|l| l.trim_start().starts_with("rate    N")),
        "{table}"
    );
    assert!(
        table
            .lines()
            .nth(2)
            .is_some_and(|l| l.trim_start().starts_with("0.25    5")),
        "{table}"
    );
    // One point: --rate picks it, and the trial is the single-rate file's.
    let trial = |file: &str, extra: &[&str]| {
        let mut args = vec![
            "simulate",
            file,
            "--patients",
            "5",
            "--mechanism",
            "regret-iterative",
            "--draw",
            "1",
            "--trial",
            "2",
            "--json",
        ];
        args.extend_from_slice(extra);
        scenario(&args)
    };
    let picked = trial(f, &["--rate", "0.8"]);
    assert!(picked.status.success(), "{}", stderr(&picked));
    assert_eq!(picked.stdout, trial(n, &[]).stdout);
    assert_ne!(
        picked.stdout,
        trial(f, &["--rate", "2"]).stdout,
        "the rate matters"
    );
    let inspect = json(&scenario(&[
        "inspect",
        f,
        "--patients",
        "5",
        "--draw",
        "0",
        "--patient",
        "4",
        "--rate",
        "0.25",
        "--json",
    ]));
    assert!(inspect["arrival"].as_u64().is_some(), "{inspect}");
    // Deployed, the arrivals are the single-rate file's (the scenario's
    // name is the ward's `scenario`, in no stream).
    let arrivals = |file: &str, extra: &[&str], name: &str| {
        let out = dir.path().join(name);
        let mut args = vec![
            "deploy",
            file,
            "--patients",
            "5",
            "--mechanism",
            "fcfs",
            "--draw",
            "0",
            "--trial",
            "0",
            "--out",
            out.to_str().expect("utf-8"),
        ];
        args.extend_from_slice(extra);
        let done = scenario(&args);
        assert!(done.status.success(), "{}", stderr(&done));
        let ward: Value = serde_json::from_str(
            &std::fs::read_to_string(out.join("ward.json")).expect("ward.json"),
        )
        .expect("json");
        ward["arrivals"].clone()
    };
    let deployed = arrivals(f, &["--rate", "0.8"], "d-sweep");
    assert!(
        deployed.as_array().is_some_and(|a| a.len() == 5),
        "{deployed}"
    );
    assert_eq!(deployed, arrivals(n, &[], "d-near"));
    let h = "scenarios/setup-h.toml";
    for (args, words) in [
        (
            vec![
                "simulate",
                f,
                "--patients",
                "5",
                "--mechanism",
                "fcfs",
                "--draw",
                "0",
                "--trial",
                "0",
            ],
            vec!["--rate is needed", "g.toml sweeps it over [0.25, 0.8, 2]"],
        ),
        (
            vec![
                "inspect",
                f,
                "--patients",
                "5",
                "--draw",
                "0",
                "--patient",
                "0",
            ],
            vec!["--rate is needed"],
        ),
        (
            vec![
                "simulate",
                f,
                "--patients",
                "5",
                "--mechanism",
                "fcfs",
                "--draw",
                "0",
                "--trial",
                "0",
                "--rate",
                "0",
            ],
            vec!["--rate", "positive number of patients per step", "found 0"],
        ),
        (
            vec![
                "simulate",
                f,
                "--patients",
                "5",
                "--mechanism",
                "fcfs",
                "--draw",
                "0",
                "--trial",
                "0",
                "--rate",
                "NaN",
            ],
            vec!["--rate", "found NaN"],
        ),
        (
            vec![
                "simulate",
                h,
                "--patients",
                "3",
                "--mechanism",
                "fcfs",
                "--draw",
                "0",
                "--trial",
                "0",
                "--rate",
                "0.8",
            ],
            vec!["--rate: 0.8", "setup-h.toml has no Poisson arrivals"],
        ),
    ] {
        check_error(&scenario(&args), &words);
    }
    // Without Poisson arrivals: no rate anywhere.
    let small = scenario_file(&dir, "small.toml", SMALL);
    let out_small = dir.path().join("out-small");
    let plain = json(&scenario(&[
        "run",
        small.to_str().expect("utf-8"),
        "--json",
        "--out",
        out_small.to_str().expect("utf-8"),
    ]));
    assert!(plain["results"]
        .as_array()
        .expect("results")
        .iter()
        .all(|r| r.get("rate").is_none()));
    let csv = std::fs::read_to_string(out_small.join("small.csv")).expect("csv");
    assert!(!csv.contains("rate"), "{csv}");
}

/// The benchmark binary takes bad flags as every binary does: one line
/// naming the flag and the value, exit 2, before anything is started.
#[test]
fn netbench_names_a_bad_mechanism_and_exits_2() {
    let out = std::process::Command::new(crate::support::bin("netbench"))
        .args(["--mechanism", "nope"])
        .output()
        .expect("netbench runs");
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = stderr(&out);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("--mechanism") && err.contains("\"nope\""),
        "{err}"
    );
}

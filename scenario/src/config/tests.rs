//! The scenario file's validation, through `Scenario::parse`: what a good
//! file gives, and the one-line message of each refusal.

use super::*;

const GOOD: &str = r#"
name = "t"
patients = [2, 3]
resources = 4
conditions = 4
pathway_length = 4
horizon = "10N"
draws = 2
trials = 3
mechanisms = ["regret-iterative", "fcfs"]
seed = 7
"#;

fn parse(text: &str) -> Result<Scenario, String> {
    Scenario::parse(text, Path::new("s.toml")).map_err(|e| e.to_string())
}

#[test]
fn a_good_file_parses() {
    let s = parse(GOOD).expect("valid");
    assert_eq!(s.patients, vec![2, 3]);
    assert_eq!(s.horizon, Horizon::PerPatient(10));
    assert_eq!(s.points().len(), 2);
    assert_eq!(s.points()[1].horizon, 30);
    assert_eq!(s.uct, UctConfig::default());
    let s = parse(&format!(
        "{GOOD}\n[uct]\nmilliseconds = 250\nexploration = 2\nthreads = 2"
    ))
    .expect("valid");
    assert_eq!(
        s.uct,
        UctConfig {
            budget: Budget::Millis(250),
            exploration: 2.0,
            threads: 2,
            trials: None,
        }
    );
}

#[test]
fn belief_modes_sweep_innermost_and_default_to_the_papers() {
    assert_eq!(parse(GOOD).expect("valid").beliefs, vec![BeliefMode::Paper]);
    let s = parse(&format!("beliefs = [\"paper\", \"calibrated\"]\n{GOOD}")).expect("valid");
    let points = s.points();
    assert_eq!(points.len(), 4);
    assert_eq!(points[0].beliefs, BeliefMode::Paper);
    assert_eq!(points[1].beliefs, BeliefMode::Calibrated);
    // Modes share their sizes: the same streams.
    assert_eq!(points[0].point, points[1].point);
    let s = parse(&format!("beliefs = \"learned\"\n{GOOD}")).expect("valid");
    assert_eq!(s.beliefs, vec![BeliefMode::Learned]);
    let cases: &[(&str, &[&str])] = &[
        (
            "beliefs = \"guessed\"",
            &["`beliefs`", "\"guessed\"", "paper, learned, calibrated"],
        ),
        ("beliefs = []", &["`beliefs`", "at least one"]),
        ("beliefs = [\"paper\", \"paper\"]", &["`beliefs`", "twice"]),
        ("beliefs = 3", &["`beliefs`", "integer 3"]),
    ];
    for (line, words) in cases {
        let msg = parse(&format!("{line}\n{GOOD}")).expect_err(line);
        for w in *words {
            assert!(msg.contains(w), "{line}: {msg} lacks {w}");
        }
    }
}

#[test]
fn a_ward_beyond_the_papers_parses_and_defaults_to_specs() {
    let s = parse(GOOD).expect("valid");
    assert!(s.ward.is_spec());
    assert_eq!(s.ward.feature(), None);
    let s = parse(&format!(
        "{GOOD}\n[ward]\ncopies = [2, 1, 1, 3]\ndurations = 2\nnames = [\"a\", \"b\", \"c\", \"d\"]\nprecedence = 0.5\n[arrivals]\nsteps = [0, 1, 1, 4]\n"
    ))
    .expect("valid");
    assert_eq!(s.ward.copies.of(4), vec![2, 1, 1, 3]);
    assert_eq!(s.ward.durations.of(4), vec![2; 4]);
    assert_eq!(s.ward.name(3), "d");
    assert_eq!(s.ward.precedence, 0.5);
    assert_eq!(s.ward.arrivals, Arrivals::Fixed(vec![0, 1, 1, 4]));
    assert_eq!(s.ward.feature(), Some("[arrivals]"));
    let s = parse(&format!("{GOOD}\n[arrivals]\nrate = 0.25\n")).expect("valid");
    assert_eq!(s.ward.arrivals, Arrivals::Poisson(vec![0.25]));
    // Only labels: still the paper's ward (docs/model.md §1.3).
    let s = parse(&format!(
        "{GOOD}\n[ward]\nnames = [\"a\", \"b\", \"c\", \"d\"]\ncopies = 1\n"
    ))
    .expect("valid");
    assert!(s.ward.is_spec());
}

/// `[arrivals] rate` sweeps: the outermost axis, each rate's points in
/// its own file's order, and no stream coordinate.
#[test]
fn a_swept_rate_is_the_outermost_axis_and_no_stream_coordinate() {
    let sweep = parse(&format!("{GOOD}\n[arrivals]\nrate = [2, 0.25]\n")).expect("valid");
    assert_eq!(sweep.ward.arrivals, Arrivals::Poisson(vec![2.0, 0.25]));
    assert_eq!(sweep.ward.rates(), &[2.0, 0.25]);
    let points = sweep.points();
    let rates: Vec<Option<f64>> = points.iter().map(|p| p.rate).collect();
    assert_eq!(rates, [Some(2.0), Some(2.0), Some(0.25), Some(0.25)]);
    for rate in [2.0, 0.25] {
        let single = parse(&format!("{GOOD}\n[arrivals]\nrate = {rate:?}\n")).expect("valid");
        let own: Vec<SweepPoint> = points
            .iter()
            .copied()
            .filter(|p| p.rate == Some(rate))
            .collect();
        assert_eq!(own, single.points(), "rate {rate}");
        assert_eq!(single.point(3, 4, 4).rate, Some(rate));
    }
    // The same sizes at both rates: the same streams.
    assert_eq!(points[0].point, points[2].point);
    assert_eq!(points[1].point, points[3].point);
    // One value and a list of one are the same file.
    assert_eq!(
        parse(&format!("{GOOD}\n[arrivals]\nrate = 0.8\n")),
        parse(&format!("{GOOD}\n[arrivals]\nrate = [0.8]\n"))
    );
    // Without Poisson arrivals no point has a rate.
    let plain = parse(GOOD).expect("valid");
    assert!(plain.points().iter().all(|p| p.rate.is_none()));
    assert_eq!(plain.ward.rate_of(&plain.points()[0]), None);
    let fixed = parse(&format!("{GOOD}\n[arrivals]\nsteps = [0, 1, 2]\n")).expect("valid");
    assert!(fixed.points().iter().all(|p| p.rate.is_none()));
    // A point made without a scenario takes the ward's first rate.
    assert_eq!(
        sweep.ward.rate_of(&SweepPoint::new(2, 4, 4, 4, 20)),
        Some(2.0)
    );
}

#[test]
fn bad_wards_name_the_field_and_the_value() {
    // (the tables' text, words the one-line error must hold)
    let cases: &[(&str, &[&str])] = &[
        (
            "[ward]\nbeds = 3",
            &[
                "`ward.beds`",
                "unknown field",
                "copies, durations, names, precedence",
            ],
        ),
        (
            "[ward]\ncopies = 0",
            &["`ward.copies`", "positive integer", "integer 0"],
        ),
        (
            "[ward]\ncopies = [1, 0, 1, 1]",
            &["`ward.copies`", "entry 1", "integer 0"],
        ),
        (
            "[ward]\ncopies = [1, 2]",
            &["`ward.copies`", "2 entries", "resources = 4"],
        ),
        (
            "[ward]\ndurations = -1",
            &["`ward.durations`", "integer -1"],
        ),
        (
            "[ward]\ndurations = 70000",
            &["`ward.durations`", "70000 steps", "65535"],
        ),
        (
            "[ward]\nnames = [\"a\", \"a\", \"b\", \"c\"]",
            &["`ward.names`", "\"a\"", "twice"],
        ),
        (
            "[ward]\nnames = [\"a\"]",
            &["`ward.names`", "1 names", "resources = 4"],
        ),
        (
            "[ward]\nprecedence = 1.5",
            &["`ward.precedence`", "[0, 1]", "1.5"],
        ),
        (
            "[ward]\nprecedence = \"some\"",
            &["`ward.precedence`", "string"],
        ),
        ("ward = 3", &["`ward`", "expected a table"]),
        (
            "[arrivals]\nsteps = [0, 2, 1, 3]",
            &[
                "`arrivals.steps`",
                "entry 2 (1)",
                "entry 1 (2)",
                "must not decrease",
            ],
        ),
        (
            "[arrivals]\nsteps = [0, 2]",
            &["`arrivals.steps`", "2 steps", "patients = 3"],
        ),
        (
            "[arrivals]\nsteps = [0, -2, 3]",
            &["`arrivals.steps`", "entry 1", "integer -2"],
        ),
        (
            "[arrivals]\nrate = 0",
            &["`arrivals.rate`", "positive number", "0"],
        ),
        (
            "[arrivals]\nsteps = [0, 0, 4294967295]",
            &[
                "`arrivals.steps`",
                "entry 2 (4294967295)",
                "after step 5000000",
            ],
        ),
        (
            "[arrivals]\nrate = 1e-9",
            &["`arrivals.rate`", "over about", "more than 5000000"],
        ),
        (
            "[arrivals]\nrate = 1\nsteps = [0, 0, 0]",
            &["`arrivals`", "not both", "steps = [0, 0, 0]", "rate = 1"],
        ),
        (
            "[arrivals]\nrate = [0.25, 0.8]\nsteps = [0, 0, 0]",
            &["`arrivals`", "not both", "rate = [0.25, 0.8]"],
        ),
        (
            "[arrivals]\nrate = []",
            &["`arrivals.rate`", "non-empty list", "found an empty list"],
        ),
        (
            "[arrivals]\nrate = [0.25, 0]",
            &["`arrivals.rate`", "entry 1", "positive number", "found 0"],
        ),
        (
            "[arrivals]\nrate = [0.25, -2]",
            &["`arrivals.rate`", "entry 1", "found -2"],
        ),
        (
            "[arrivals]\nrate = nan",
            &["`arrivals.rate`", "positive number", "found NaN"],
        ),
        (
            "[arrivals]\nrate = [1, inf]",
            &["`arrivals.rate`", "entry 1", "found inf"],
        ),
        (
            "[arrivals]\nrate = [0.5, 1e-9]",
            &[
                "`arrivals.rate`",
                "entry 1",
                "0.000000001 patients per step",
                "over about",
                "more than 5000000",
            ],
        ),
        (
            "[arrivals]\nrate = [0.8, 2, 0.8]",
            &["`arrivals.rate`", "entry 2", "0.8 is listed twice"],
        ),
        (
            "[arrivals]\nrate = [0.8, \"fast\"]",
            &["`arrivals.rate`", "entry 1", "string \"fast\""],
        ),
        (
            "[arrivals]\nrate = true",
            &["`arrivals.rate`", "boolean true"],
        ),
        ("[arrivals]\n", &["`arrivals`", "steps = [..] or rate = R"]),
        (
            "[arrivals]\nwhen = 3",
            &["`arrivals.when`", "unknown field"],
        ),
    ];
    for (tables, words) in cases {
        let text = if tables.starts_with('[') {
            format!("{GOOD}\n{tables}\n")
        } else {
            format!("{tables}\n{GOOD}")
        };
        let msg = parse(&text).expect_err(tables);
        assert!(msg.starts_with("s.toml: "), "{msg}");
        assert!(!msg.contains('\n'), "one line: {msg}");
        for w in *words {
            assert!(msg.contains(w), "{tables}: {msg} lacks {w}");
        }
    }
    // What runs only on the paper's ward is refused with it.
    let learned = parse(&format!(
        "beliefs = \"learned\"\n{GOOD}\n[ward]\ncopies = 2\n"
    ))
    .expect_err("learned");
    assert!(
        learned.contains("`beliefs`") && learned.contains("[ward]"),
        "{learned}"
    );
    // UCT runs every ward (docs/model.md "Where each part stands").
    parse(&format!(
        "{}\n[arrivals]\nrate = 1\n",
        GOOD.replace("\"fcfs\"]", "\"uct\"]")
    ))
    .expect("uct with arrivals");
    // A partial order over 20 positions has too many states.
    let big = GOOD
        .replace("resources = 4", "resources = 20")
        .replace("pathway_length = 4", "pathway_length = 20");
    let msg = parse(&format!("{big}\n[ward]\nprecedence = 0.2\n")).expect_err("too big");
    assert!(
        msg.contains("`pathway_length`") && msg.contains("resource states"),
        "{msg}"
    );
    parse(&format!("{big}\n")).expect("the chain of 20 is small");
}

/// A ward with named conditions, without the sizes they fix.
const NAMED: &str = r#"
name = "ed"
patients = [2, 3]
horizon = 8
draws = 2
trials = 3
mechanisms = ["regret-iterative", "fcfs"]
seed = 7

[ward]
names = ["triage", "bloods", "x-ray", "ct"]

[[ward.condition]]
name = "minor"
pathway = ["triage"]
share = 3

[[ward.condition]]
name = "chest pain"
pathway = ["bloods", "triage", "x-ray", "ct"]
after = { bloods = ["triage"], x-ray = ["triage"], ct = ["bloods", "x-ray"] }
criticality = 1.5
share = 1
"#;

#[test]
fn named_conditions_fix_the_sizes_and_sort_their_pathways() {
    let s = parse(NAMED).expect("valid");
    assert_eq!(s.resources, vec![4]);
    assert_eq!(s.conditions, 2);
    assert_eq!(s.pathway_length, vec![4], "the longest pathway");
    assert_eq!(s.ward.feature(), Some("[[ward.condition]]"));
    let [minor, chest] = &s.ward.conditions[..] else {
        panic!("two conditions")
    };
    assert_eq!(minor.name, "minor");
    assert_eq!(minor.pathway, vec![0]);
    assert!(minor.after.is_empty(), "no `after`: a chain");
    assert_eq!(minor.criticality, None);
    assert_eq!(minor.share, Some(3.0));
    // bloods was listed before triage, which it must follow: sorted,
    // triage first, then the listed order among the free.
    assert_eq!(chest.pathway, vec![0, 1, 2, 3]);
    assert_eq!(chest.after, vec![0, 0b1, 0b1, 0b110]);
    assert_eq!(chest.criticality, Some(1.5));
    // An order that already is a linear extension is kept.
    let kept = parse(&NAMED.replace(
        "[\"bloods\", \"triage\", \"x-ray\", \"ct\"]",
        "[\"triage\", \"x-ray\", \"bloods\", \"ct\"]",
    ))
    .expect("valid");
    assert_eq!(kept.ward.conditions[1].pathway, vec![0, 2, 1, 3]);
    assert_eq!(kept.ward.conditions[1].after, vec![0, 0b1, 0b1, 0b110]);
    // The sizes they fix may be written out.
    let written = format!("resources = 4\nconditions = 2\npathway_length = 4\n{NAMED}");
    assert_eq!(parse(&written).expect("valid"), s);
    // Every point has them.
    assert!(s.points().iter().all(|p| (
        p.point.resources,
        p.point.conditions,
        p.point.pathway_length
    ) == (4, 2, 4)));
}

#[test]
fn bad_named_conditions_name_the_field_and_the_value() {
    // (what replaces what in NAMED, words the one-line error must hold)
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "name = \"minor\"",
            "name = \"minor\"\nbeds = 2",
            &[
                "`ward.condition[0].beds`",
                "unknown field",
                "name, pathway, after",
            ],
        ),
        (
            "pathway = [\"triage\"]",
            "pathway = [\"triage\", \"mri\"]",
            &[
                "`ward.condition[0].pathway`",
                "\"minor\"",
                "\"mri\"",
                "not a resource",
                "triage, bloods, x-ray, ct",
            ],
        ),
        (
            "pathway = [\"triage\"]",
            "pathway = [\"triage\", \"triage\"]",
            &["`ward.condition[0].pathway`", "\"triage\" is listed twice"],
        ),
        (
            "pathway = [\"triage\"]",
            "pathway = []",
            &["`ward.condition[0].pathway`", "non-empty list", "array []"],
        ),
        (
            "pathway = [\"triage\"]",
            "pathway = [3]",
            &["`ward.condition[0].pathway`", "resource name", "integer 3"],
        ),
        (
            "pathway = [\"triage\"]",
            "",
            &["`ward.condition[0].pathway`", "missing"],
        ),
        (
            "ct = [\"bloods\", \"x-ray\"]",
            "ct = [\"bloods\", \"x-ray\"], triage = [\"ct\"]",
            &[
                "`ward.condition[1].after`",
                "\"chest pain\"",
                "a cycle: ",
                "triage -> ",
                "ct -> triage",
            ],
        ),
        (
            "ct = [\"bloods\", \"x-ray\"]",
            "ct = [\"ct\"]",
            &["`ward.condition[1].after`", "\"ct\" after itself"],
        ),
        (
            "ct = [\"bloods\", \"x-ray\"]",
            "ct = [\"mri\"]",
            &["`ward.condition[1].after`", "\"mri\" is not a resource"],
        ),
        (
            "pathway = [\"bloods\", \"triage\", \"x-ray\", \"ct\"]",
            "pathway = [\"bloods\", \"triage\", \"x-ray\"]",
            &["`ward.condition[1].after`", "\"ct\" is not on its pathway"],
        ),
        (
            "ct = [\"bloods\", \"x-ray\"]",
            "ct = \"bloods\"",
            &[
                "`ward.condition[1].after`",
                "ct = expected a list",
                "string \"bloods\"",
            ],
        ),
        (
            "after = { bloods = [\"triage\"], x-ray = [\"triage\"], ct = [\"bloods\", \"x-ray\"] }",
            "after = 3",
            &["`ward.condition[1].after`", "expected a table", "integer 3"],
        ),
        (
            "criticality = 1.5",
            "criticality = 3",
            &["`ward.condition[1].criticality`", "[1, 2]", "found 3"],
        ),
        (
            "criticality = 1.5",
            "criticality = \"high\"",
            &[
                "`ward.condition[1].criticality`",
                "expected a number",
                "string \"high\"",
            ],
        ),
        (
            "share = 3",
            "share = 0",
            &["`ward.condition[0].share`", "positive number", "found 0"],
        ),
        (
            "share = 3",
            "share = -1.5",
            &["`ward.condition[0].share`", "found -1.5"],
        ),
        (
            "share = 1\n",
            "\n",
            &[
                "`ward.condition[1].share`",
                "every condition or to none",
                "\"minor\" has one",
                "\"chest pain\" has none",
            ],
        ),
        (
            "name = \"chest pain\"",
            "name = \"minor\"",
            &[
                "`ward.condition[1].name`",
                "\"minor\" is the name of condition 0 too",
            ],
        ),
        (
            "name = \"minor\"",
            "name = \"\"",
            &["`ward.condition[0].name`", "non-empty string"],
        ),
        (
            "names = [\"triage\", \"bloods\", \"x-ray\", \"ct\"]",
            "copies = 1",
            &["`ward.names`", "missing", "[[ward.condition]]"],
        ),
        (
            "names = [\"triage\", \"bloods\", \"x-ray\", \"ct\"]",
            "names = [\"triage\", \"bloods\", \"x-ray\", \"ct\"]\ncopies = [1, 0, 1, 1]",
            &["`ward.copies`", "entry 1", "integer 0"],
        ),
        (
            "names = [\"triage\", \"bloods\", \"x-ray\", \"ct\"]",
            "names = [\"triage\", \"bloods\", \"x-ray\", \"ct\"]\nprecedence = 0.5",
            &["`ward.precedence`", "not both"],
        ),
        (
            "seed = 7",
            "seed = 7\nresources = [4, 5]",
            &["`ward.names`", "4 names", "resources = 5"],
        ),
        (
            "seed = 7",
            "seed = 7\nresources = [4, 4]",
            &["`resources`", "[4, 4]", "fixes it to the 4 resources"],
        ),
        (
            "seed = 7",
            "seed = 7\nconditions = 3",
            &[
                "`conditions`",
                "3, but [[ward.condition]] names 2 conditions",
            ],
        ),
        (
            "seed = 7",
            "seed = 7\npathway_length = [3, 4]",
            &["`pathway_length`", "[3, 4]", "longest pathway, 4"],
        ),
        (
            "seed = 7",
            "seed = 7\nbeliefs = \"learned\"",
            &["`beliefs`", "[[ward.condition]]"],
        ),
    ];
    for (from, to, words) in cases {
        assert!(NAMED.contains(from), "{from}");
        let text = NAMED.replacen(from, to, 1);
        let msg = parse(&text).expect_err(to);
        assert!(msg.starts_with("s.toml: "), "{msg}");
        assert!(!msg.contains('\n'), "one line: {msg}");
        for w in *words {
            assert!(msg.contains(w), "{to:?}: {msg:?} lacks {w:?}");
        }
    }
    // A pathway whose states would not fit.
    let names: Vec<String> = (0..30).map(|r| format!("\"r{r}\"")).collect();
    let big = format!(
        "name = \"big\"\npatients = 2\nhorizon = 4\ndraws = 1\ntrials = 1\nmechanisms = [\"fcfs\"]\nseed = 1\n[ward]\nnames = [{0}]\n[[ward.condition]]\nname = \"all\"\npathway = [{0}]\nafter = {{}}\n",
        names.join(", ")
    );
    let msg = parse(&big).expect_err("too many states");
    assert!(
        msg.contains("`ward.condition[0].pathway`") && msg.contains("resource states"),
        "{msg}"
    );
    // The same 30 resources as a chain are small.
    parse(&big.replace("after = {}\n", "")).expect("a chain of 30");
}

#[test]
fn uct_refuses_populations_it_cannot_key() {
    let text = GOOD
        .replace("patients = [2, 3]", "patients = [2, 65]")
        .replace("\"fcfs\"]", "\"uct\"]");
    let msg = parse(&text).expect_err("65 patients with uct");
    assert!(msg.contains("`patients`") && msg.contains("65"), "{msg}");
    // Without uct the same sizes are fine.
    let text = GOOD.replace("patients = [2, 3]", "patients = [2, 65]");
    assert!(parse(&text).is_ok());
}

/// Each bad input and the words its one-line error must contain.
#[test]
fn bad_files_name_the_field_and_the_value() {
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "seed = 7",
            "seed = 7\ncolour = 3",
            &["s.toml", "`colour`", "unknown field"],
        ),
        (
            "draws = 2",
            "draws = \"two\"",
            &["`draws`", "string \"two\""],
        ),
        ("draws = 2", "draws = 0", &["`draws`", "integer 0"]),
        ("trials = 3", "trials = -3", &["`trials`", "integer -3"]),
        (
            "patients = [2, 3]",
            "patients = [2, 0]",
            &["`patients`", "entry 1", "integer 0"],
        ),
        (
            "patients = [2, 3]",
            "patients = []",
            &["`patients`", "empty list"],
        ),
        (
            "pathway_length = 4",
            "pathway_length = 5",
            &["`pathway_length`", "5", "resources = 4"],
        ),
        (
            "horizon = \"10N\"",
            "horizon = 0",
            &["`horizon`", "integer 0"],
        ),
        (
            "horizon = \"10N\"",
            "horizon = \"0N\"",
            &["`horizon`", "\"0N\""],
        ),
        (
            "horizon = \"10N\"",
            "horizon = \"ten\"",
            &["`horizon`", "\"ten\""],
        ),
        (
            "mechanisms = [\"regret-iterative\", \"fcfs\"]",
            "mechanisms = [\"regret-iterative\", \"lottery\"]",
            &["`mechanisms`", "entry 1", "\"lottery\""],
        ),
        ("seed = 7", "seed = -1", &["`seed`", "integer -1"]),
        ("seed = 7", "", &["`seed`", "missing"]),
        (
            "seed = 7",
            "seed = = 7",
            &["s.toml", "not valid TOML", "line"],
        ),
    ];
    for (from, to, words) in cases {
        let text = GOOD.replace(from, to);
        let msg = parse(&text).expect_err(to);
        assert!(!msg.contains('\n'), "one line: {msg}");
        for w in *words {
            assert!(msg.contains(w), "{to:?}: {msg:?} lacks {w:?}");
        }
    }
}

/// The shapes of `raw` in front of the validation: each table refuses its
/// first unknown key in sorted order (not the file's order), whichever
/// table it is and however it is written.
#[test]
fn unknown_keys_are_refused_in_every_table_by_the_first_in_sorted_order() {
    const TOP: &str = "name, patients, resources, conditions, pathway_length, horizon, draws, trials, mechanisms, seed, uct, beliefs, priced, ward, arrivals";
    const UCT: &str = "rollouts, milliseconds, exploration, threads, trials";
    const WARD: &str = "copies, durations, names, precedence, condition";
    const ARRIVALS: &str = "steps, rate";
    const CONDITION: &str = "name, pathway, after, criticality, share";
    // (the file, the field refused, its known fields)
    let cases: Vec<(String, &str, &str)> = vec![
        (format!("zeta = 1\nalpha = 2\n{GOOD}"), "alpha", TOP),
        (
            GOOD.replace("seed = 7", "seed = 7\nseeds = 1\nDraws = 1"),
            "Draws",
            TOP,
        ),
        (
            format!("{GOOD}\n[uct]\nzeta = 1\nalpha = 2\n"),
            "uct.alpha",
            UCT,
        ),
        (
            format!("uct = {{ zeta = 1, alpha = 2 }}\n{GOOD}"),
            "uct.alpha",
            UCT,
        ),
        (format!("{GOOD}\n[uct.deep]\nx = 1\n"), "uct.deep", UCT),
        (
            format!("{GOOD}\n[ward]\nzeta = 1\nbeds = 2\n"),
            "ward.beds",
            WARD,
        ),
        (
            format!("{GOOD}\n[arrivals]\nrate = 1\nzeta = 1\nwhen = 2\n"),
            "arrivals.when",
            ARRIVALS,
        ),
        (
            NAMED.replace(
                "name = \"chest pain\"",
                "name = \"chest pain\"\nzeta = 1\nbeds = 2",
            ),
            "ward.condition[1].beds",
            CONDITION,
        ),
        (
            NAMED.replace("share = 3", "share = 3\n[ward.condition.zeta]\nx = 1"),
            "ward.condition[0].zeta",
            CONDITION,
        ),
    ];
    for (text, field, known) in &cases {
        assert_eq!(
            parse(text).expect_err(field),
            format!("s.toml: field `{field}`: unknown field (known fields: {known})"),
        );
    }
}

/// A table written as something else is refused with what it is, at its
/// place; so is a list of conditions that is no list of tables.
#[test]
fn a_table_of_the_wrong_type_is_refused_with_what_it_is() {
    let named = |ward: &str| {
        format!(
            "{}\n{ward}\n",
            &NAMED[..NAMED.find("[[ward.condition]]").expect("named")]
        )
    };
    // (the file, the one-line message)
    let cases: Vec<(String, &str)> =
        vec![
        (format!("uct = 3\n{GOOD}"), "s.toml: field `uct`: expected a table, found integer 3"),
        (
            format!("ward = \"icu\"\n{GOOD}"),
            "s.toml: field `ward`: expected a table, found string \"icu\"",
        ),
        (
            format!("arrivals = [1, 2]\n{GOOD}"),
            "s.toml: field `arrivals`: expected a table, found array [1, 2]",
        ),
        (
            format!("{GOOD}\n[[uct]]\nrollouts = 5\n"),
            "s.toml: field `uct`: expected a table, found array [{ rollouts = 5 }]",
        ),
        (
            named("condition = 3"),
            "s.toml: field `ward.condition`: expected [[ward.condition]] tables, found integer 3",
        ),
        (
            named("condition = []"),
            "s.toml: field `ward.condition`: expected at least one condition, found an empty list",
        ),
        (
            named("condition = [{ name = \"minor\", pathway = [\"triage\"] }, true]"),
            "s.toml: field `ward.condition[1]`: expected a table, found boolean true",
        ),
    ];
    for (text, message) in &cases {
        assert_eq!(parse(text).expect_err(text), *message);
    }
    // A datetime stays a datetime, at a table's place and at a leaf's.
    for (text, start) in [
        (
            format!("uct = 1979-05-27\n{GOOD}"),
            "s.toml: field `uct`: expected a table, found datetime ",
        ),
        (
            GOOD.replace("draws = 2", "draws = 1979-05-27"),
            "s.toml: field `draws`: expected a positive integer, found datetime ",
        ),
        (
            format!("{GOOD}\n[uct]\nthreads = 07:32:00\n"),
            "s.toml: field `uct.threads`: expected a positive integer, found datetime ",
        ),
    ] {
        let message = parse(&text).expect_err(&text);
        assert!(message.starts_with(start), "{message}");
    }
}

/// A file with several faults is refused for the one the validation meets
/// first: the top level's keys, then its values in order, `[uct]`,
/// `beliefs`, `[ward]` (whose names a named condition needs are read
/// before the sizes they fix), `[arrivals]`.
#[test]
fn the_first_fault_in_the_order_of_the_checks_is_the_one_refused() {
    // (the file, the field refused)
    let cases: Vec<(String, &str)> = vec![
        (
            format!(
                "zeta = 1\n{}\n[uct]\nbeta = 1\n",
                GOOD.replace("draws = 2", "draws = 0")
            ),
            "zeta",
        ),
        (
            format!(
                "{}\n[uct]\nzeta = 1\n",
                GOOD.replace("draws = 2", "draws = 0")
            ),
            "draws",
        ),
        (
            format!("uct = 3\n{}", GOOD.replace("seed = 7", "seed = -1")),
            "seed",
        ),
        (
            format!("{GOOD}\n[uct]\nzeta = 1\n[ward]\nzeta = 1\n"),
            "uct.zeta",
        ),
        (
            format!("beliefs = 3\n{GOOD}\n[ward]\nzeta = 1\n"),
            "beliefs",
        ),
        (
            format!("{GOOD}\n[ward]\nzeta = 1\n[arrivals]\nzeta = 1\n"),
            "ward.zeta",
        ),
        (
            format!("{GOOD}\n[ward]\ncopies = 0\n[arrivals]\nzeta = 1\n"),
            "ward.copies",
        ),
        (
            NAMED.replace(
                "names = [\"triage\", \"bloods\", \"x-ray\", \"ct\"]",
                "beds = 1",
            ),
            "ward.names",
        ),
        (
            NAMED.replace("names = [\"triage\"", "beds = 1\nnames = [\"triage\""),
            "ward.beds",
        ),
        (
            NAMED
                .replace("draws = 2", "draws = 0")
                .replace("share = 3", "share = 3\nzeta = 1"),
            "draws",
        ),
    ];
    for (text, field) in &cases {
        let message = parse(text).expect_err(field);
        assert!(
            message.starts_with(&format!("s.toml: field `{field}`: ")),
            "{field}: {message}"
        );
    }
}

/// A few shipped scenarios, one per table, parse to what they always
/// parsed to.
#[test]
fn shipped_scenarios_parse_to_what_they_say() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let load = |file: &str| Scenario::load(&root.join(file)).expect(file);
    let all = [
        Method::Auction(auctioneer::Mechanism::RegretIterative),
        Method::Auction(auctioneer::Mechanism::RegretSingle),
        Method::Auction(auctioneer::Mechanism::ValueIterative),
        Method::Auction(auctioneer::Mechanism::Fcfs),
        Method::Auction(auctioneer::Mechanism::SickestFirst),
        Method::Auction(auctioneer::Mechanism::RegretMatching),
    ];
    let paper = Scenario {
        name: "paper-a".into(),
        patients: (2..=10).collect(),
        resources: vec![4],
        conditions: 4,
        pathway_length: vec![4],
        horizon: Horizon::PerPatient(10),
        draws: 10,
        trials: 100,
        mechanisms: all[..5].to_vec(),
        seed: 2013,
        uct: UctConfig::default(),
        beliefs: vec![BeliefMode::Paper],
        priced: protocol::prices::PriceSettings::default(),
        ward: Ward::default(),
    };
    assert_eq!(load("scenarios/paper-a.toml"), paper);
    assert_eq!(
        load("scenarios/uct-a-small.toml"),
        Scenario {
            name: "uct-a-small".into(),
            patients: vec![2, 3, 4],
            trials: 20,
            mechanisms: vec![all[0], Method::Uct],
            uct: UctConfig {
                budget: Budget::Rollouts(2000),
                ..UctConfig::default()
            },
            ..paper.clone()
        }
    );
    assert_eq!(
        load("scenarios/setup-h.toml"),
        Scenario {
            name: "setup-h".into(),
            mechanisms: all.to_vec(),
            ward: Ward {
                copies: PerResource::List(vec![2, 1, 1, 2]),
                durations: PerResource::List(vec![1, 3, 2, 1]),
                names: ["triage", "scanner", "lab", "nurse"]
                    .map(String::from)
                    .to_vec(),
                ..Ward::default()
            },
            ..paper.clone()
        }
    );
    assert_eq!(
        load("scenarios/setup-g.toml"),
        Scenario {
            name: "setup-g".into(),
            patients: vec![5, 10, 20, 40],
            horizon: Horizon::Steps(40),
            mechanisms: all.to_vec(),
            ward: Ward {
                arrivals: Arrivals::Poisson(vec![0.25, 0.8, 2.0]),
                ..Ward::default()
            },
            ..paper.clone()
        }
    );
    assert_eq!(
        load("tests/data/ward-beyond.toml"),
        Scenario {
            name: "ward-beyond".into(),
            patients: vec![7],
            conditions: 3,
            pathway_length: vec![3],
            horizon: Horizon::Steps(8),
            draws: 1,
            trials: 2,
            mechanisms: vec![all[0]],
            seed: 5,
            ward: Ward {
                copies: PerResource::List(vec![2, 1, 1, 1]),
                durations: PerResource::List(vec![1, 2, 1, 3]),
                precedence: 0.3,
                arrivals: Arrivals::Fixed(vec![0, 0, 1, 10, 10, 11, 13]),
                ..Ward::default()
            },
            ..paper.clone()
        }
    );
    let condition = |name: &str, pathway: &[u32], after: &[u64], share: f64| NamedCondition {
        name: name.into(),
        pathway: pathway.to_vec(),
        after: after.to_vec(),
        criticality: None,
        share: Some(share),
    };
    let either_order = [0, 0b1, 0b1, 0b110, 0b1000];
    assert_eq!(
        load("scenarios/setup-j.toml"),
        Scenario {
            name: "setup-j".into(),
            patients: vec![10, 20, 40, 80],
            resources: vec![6],
            conditions: 6,
            pathway_length: vec![5],
            horizon: Horizon::Steps(12),
            mechanisms: all.to_vec(),
            ward: Ward {
                copies: PerResource::List(vec![2, 2, 1, 1, 1, 4]),
                durations: PerResource::List(vec![1, 2, 1, 1, 2, 2]),
                names: ["triage", "bloods", "x-ray", "ct", "specialist", "bed"]
                    .map(String::from)
                    .to_vec(),
                arrivals: Arrivals::Poisson(vec![1.46]),
                conditions: vec![
                    condition("minor", &[0, 5], &[], 0.322),
                    condition("injury", &[0, 2, 5], &[], 0.29),
                    condition("medical", &[0, 1, 5], &[], 0.233),
                    condition("chest pain", &[0, 1, 2, 4, 5], &either_order, 0.055),
                    condition("abdominal pain", &[0, 1, 3, 4, 5], &[], 0.08),
                    NamedCondition {
                        criticality: Some(2.0),
                        ..condition("stroke", &[0, 3, 1, 4, 5], &either_order, 0.02)
                    },
                ],
                ..Ward::default()
            },
            ..paper.clone()
        }
    );
}

/// `[priced]`: the defaults when absent, each key read, and every bad
/// value refused naming its field.
#[test]
fn the_priced_table_is_read_and_checked() {
    use protocol::prices::{Plan, PriceSettings};
    let base = "name = \"p\"\npatients = 3\nresources = 4\nconditions = 4\npathway_length = 4\nhorizon = 30\ndraws = 1\ntrials = 1\nmechanisms = [\"regret-iterative\"]\nseed = 1\nbeliefs = \"priced\"\n";
    let s = parse(base).expect("valid");
    assert_eq!(s.priced, PriceSettings::default());
    assert_eq!(s.points()[0].priced, PriceSettings::default());
    let s = parse(&format!(
        "{base}[priced]\nevery = 5\nrounds = 12\nstep = 0.5\nplan = \"belief\"\n"
    ))
    .expect("valid");
    assert_eq!(
        s.priced,
        PriceSettings {
            every: 5,
            rounds: 12,
            step: 0.5,
            plan: Plan::Belief
        }
    );
    for (table, field) in [
        ("every = -1", "priced.every"),
        ("rounds = 0", "priced.rounds"),
        ("rounds = 20000", "priced.rounds"),
        ("step = 0", "priced.step"),
        ("step = \"big\"", "priced.step"),
        ("plan = \"lucky\"", "priced.plan"),
        ("often = 1", "priced.often"),
    ] {
        let e = parse(&format!("{base}[priced]\n{table}\n")).expect_err(table);
        assert!(e.contains(field), "{table}: {e}");
    }
}

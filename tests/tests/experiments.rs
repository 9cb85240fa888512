use crate::support::{json, root, scenario, stderr};
use std::path::Path;

/// Reduces a shipped scenario so that CI can run it: one draw, two trials,
/// the first and last value of each swept size, UCT at 20 rollouts on one
/// trial. Everything else (sizes, mechanisms, horizon rule, belief modes) is
/// the file's own.
fn reduce(text: &str) -> (String, usize, usize) {
    let mut table: toml::Table = text.parse().expect("shipped scenario parses");
    table.insert("draws".into(), toml::Value::Integer(1));
    table.insert("trials".into(), toml::Value::Integer(2));
    let mut points = 1;
    for key in ["patients", "resources", "pathway_length"] {
        if let Some(toml::Value::Array(values)) = table.get(key) {
            let ends = vec![values[0].clone(), values[values.len() - 1].clone()];
            points *= ends.len();
            table.insert(key.into(), toml::Value::Array(ends));
        }
    }
    // Every belief mode a file sweeps is a point of its own.
    if let Some(toml::Value::Array(modes)) = table.get("beliefs") {
        points *= modes.len();
    }
    // A swept Poisson rate is an axis too: its first and last rate.
    if let Some(toml::Value::Table(arrivals)) = table.get_mut("arrivals") {
        if let Some(toml::Value::Array(rates)) = arrivals.get("rate") {
            // Distinct: a rate is never listed twice.
            let ends = if rates.len() > 1 {
                vec![rates[0].clone(), rates[rates.len() - 1].clone()]
            } else {
                rates.clone()
            };
            points *= ends.len();
            arrivals.insert("rate".into(), toml::Value::Array(ends));
        }
    }
    let mechanisms = table["mechanisms"].as_array().expect("mechanisms").len();
    if let Some(toml::Value::Table(uct)) = table.get_mut("uct") {
        uct.remove("milliseconds");
        uct.insert("rollouts".into(), toml::Value::Integer(20));
        uct.insert("trials".into(), toml::Value::Integer(1));
    }
    (
        toml::to_string(&table).expect("serialise"),
        points,
        mechanisms,
    )
}

#[test]
fn every_shipped_scenario_runs_reduced_with_its_figures() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut names: Vec<_> = std::fs::read_dir(root().join("scenarios"))
        .expect("scenarios/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    names.sort();
    for setup in [
        "setup-a",
        "setup-b",
        "setup-c",
        "setup-d",
        "setup-e",
        "setup-f",
        "equal-time",
    ] {
        assert!(
            names
                .iter()
                .any(|p| p.file_stem().is_some_and(|s| s == setup)),
            "scenarios/{setup}.toml is missing"
        );
    }
    for path in names {
        let text = std::fs::read_to_string(&path).expect("read");
        let (reduced, points, mechanisms) = reduce(&text);
        let name = path.file_name().expect("name");
        let file = dir.path().join(name);
        std::fs::write(&file, reduced).expect("write");
        let svg = dir.path().join(Path::new(name).with_extension("svg"));
        let png = dir.path().join(Path::new(name).with_extension("png"));
        let out = scenario(&[
            "run",
            file.to_str().expect("utf-8"),
            "--json",
            "--plot",
            svg.to_str().expect("utf-8"),
            "--plot-time",
            png.to_str().expect("utf-8"),
        ]);
        let doc = json(&out);
        let rows = doc["results"].as_array().expect("results");
        assert_eq!(
            rows.len(),
            points * mechanisms,
            "{}: {}",
            path.display(),
            stderr(&out)
        );
        for row in rows {
            assert!(row["mean"].as_f64().expect("mean").is_finite());
            assert!(row["decisions"].as_u64().expect("decisions") > 0, "{row}");
            assert!(
                row["step_seconds"].as_f64().expect("step_seconds") > 0.0,
                "{row}"
            );
        }
        let svg_text = std::fs::read_to_string(&svg).expect("svg written");
        assert!(
            svg_text.contains("<svg") && svg_text.contains("regret-iterative"),
            "{}",
            svg.display()
        );
        let png_bytes = std::fs::read(&png).expect("png written");
        assert_eq!(&png_bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", png.display());
    }
}

#[test]
fn a_figure_needs_a_known_extension_and_one_swept_parameter() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = scenario(&["run", "scenarios/paper-a.toml", "--plot", "figure.gif"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("figure.gif"), "{}", stderr(&out));
    let text = std::fs::read_to_string(root().join("scenarios/setup-e.toml"))
        .expect("read")
        .replace("patients = 10", "patients = [4, 6]")
        .replace("draws = 10", "draws = 1")
        .replace("trials = 100", "trials = 1");
    let file = dir.path().join("two-sweeps.toml");
    std::fs::write(&file, text).expect("write");
    let out = scenario(&["run", file.to_str().expect("utf-8"), "--plot", "x.svg"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("patients and resources"),
        "{}",
        stderr(&out)
    );
    assert!(out.stdout.is_empty(), "the run did not start");
}

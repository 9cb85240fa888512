use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The path of a workspace binary, beside this test executable
/// (`target/<profile>/deps/tests-HASH` → `target/<profile>/<name>`).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target directory");
    let path = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        path.exists(),
        "{} is missing: run `cargo build --workspace --bins` before the tests",
        path.display()
    );
    path
}

/// The repository root, for shipped scenarios and examples.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// Runs `scenario` with `args` and returns its output.
pub fn scenario(args: &[&str]) -> Output {
    Command::new(bin("scenario"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("scenario runs")
}

pub fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Parses stdout as exactly one JSON document.
pub fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "exit {:?}, stderr: {}",
        out.status,
        stderr(out)
    );
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("stdout is not one JSON document ({e}): {}", stdout(out)))
}

/// A small scenario file in a fresh temporary directory.
pub fn scenario_file(dir: &tempfile::TempDir, name: &str, text: &str) -> PathBuf {
    let path = dir.path().join(name);
    std::fs::write(&path, text).expect("write scenario");
    path
}

/// A small, fast scenario: N = 2 and 4, 3 draws of 5 trials, all mechanisms.
pub const SMALL: &str = r#"
name = "small"
patients = [2, 4]
resources = 4
conditions = 4
pathway_length = 4
horizon = "10N"
draws = 3
trials = 5
mechanisms = ["regret-iterative", "regret-single", "value-iterative", "fcfs", "sickest-first"]
seed = 5
"#;

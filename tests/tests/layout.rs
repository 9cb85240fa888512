//! The code's layout: no two modules of a crate import each other, directly
//! or through others. A module is a file or folder directly under a
//! crate's `src/`; an edge is a `crate::NAME` path in its code (grouped
//! `crate::{a, b}` forms too), comments left out. Test code counts.

use crate::support::root;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

const CRATES: [&str; 5] = ["protocol", "net", "agent", "auctioneer", "scenario"];

/// The top-level module names a `crate::` path in `code` names: a module
/// by its name, an item the crate's root re-exports (`pub use m::{A, B}`
/// in `lib.rs`, `reexports`: item to module) by its module.
fn named(
    code: &str,
    modules: &BTreeSet<String>,
    reexports: &BTreeMap<String, String>,
) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut rest = code;
    while let Some(at) = rest.find("crate::") {
        // Not `scenario::crate::` nor an identifier ending in `crate`.
        let before = rest[..at].chars().next_back();
        rest = &rest[at + "crate::".len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            continue;
        }
        let names: Vec<String> = if let Some(group) = rest.strip_prefix('{') {
            let end = group.find('}').unwrap_or(group.len());
            group[..end]
                .split(',')
                .filter_map(|item| item.trim().split("::").next())
                .map(str::to_string)
                .collect()
        } else {
            let end = rest
                .find(|c: char| !(c.is_alphanumeric() || c == '_'))
                .unwrap_or(rest.len());
            vec![rest[..end].to_string()]
        };
        for n in names {
            if modules.contains(&n) {
                out.insert(n);
            } else if let Some(m) = reexports.get(&n) {
                out.insert(m.clone());
            }
        }
    }
    out
}

/// What a crate root re-exports: each item of a `pub use m::...` line
/// (`pub use m::A;` or `pub use m::{A, B};`, on one line or several) and
/// its module `m`.
fn reexported(lib: &str, modules: &BTreeSet<String>) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    for statement in lib.split(';') {
        let Some(rest) = statement.trim().strip_prefix("pub use ") else {
            continue;
        };
        let Some((module, items)) = rest.split_once("::") else {
            continue;
        };
        if !modules.contains(module.trim()) {
            continue;
        }
        let items = items.trim().trim_start_matches('{').trim_end_matches('}');
        for item in items.split(',') {
            let name = item.rsplit("::").next().unwrap_or("").trim();
            if !name.is_empty() {
                out.insert(name.to_string(), module.trim().to_string());
            }
        }
    }
    out
}

/// Every `.rs` file under `dir`.
fn sources(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("a source folder") {
        let path = entry.expect("an entry").path();
        if path.is_dir() {
            sources(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The crate's module graph: each top-level module and the modules it
/// names.
fn graph(krate: &str) -> BTreeMap<String, BTreeSet<String>> {
    let src = root().join(krate).join("src");
    let mut modules = BTreeSet::new();
    for entry in std::fs::read_dir(&src).expect("src") {
        let path = entry.expect("an entry").path();
        let name = path
            .file_stem()
            .and_then(|s| s.to_str())
            .expect("a name")
            .to_string();
        if path.is_dir() && name != "bin" || path.extension().is_some_and(|e| e == "rs") {
            modules.insert(name);
        }
    }
    for root_file in ["lib", "main"] {
        modules.remove(root_file);
    }
    let reexports = std::fs::read_to_string(src.join("lib.rs"))
        .map(|lib| reexported(&lib, &modules))
        .unwrap_or_default();
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for module in &modules {
        let mut files = Vec::new();
        let dir = src.join(module);
        if dir.is_dir() {
            sources(&dir, &mut files);
        }
        let file = src.join(format!("{module}.rs"));
        if file.is_file() {
            files.push(file);
        }
        let to = edges.entry(module.clone()).or_default();
        for f in files {
            let text = std::fs::read_to_string(&f).expect("a source file");
            // Whole files, so that a `use crate::{...}` over several lines
            // is read whole.
            let code: String = text
                .lines()
                .map(|line| line.split("//").next().unwrap_or(""))
                .collect::<Vec<_>>()
                .join("\n");
            to.extend(
                named(&code, &modules, &reexports)
                    .into_iter()
                    .filter(|m| m != module),
            );
        }
    }
    edges
}

/// A cycle through `start`, if there is one, as the modules on it.
fn cycle_from(edges: &BTreeMap<String, BTreeSet<String>>, start: &str) -> Option<Vec<String>> {
    let mut path = vec![start.to_string()];
    let mut seen = BTreeSet::new();
    fn walk(
        edges: &BTreeMap<String, BTreeSet<String>>,
        start: &str,
        path: &mut Vec<String>,
        seen: &mut BTreeSet<String>,
    ) -> bool {
        let last = path.last().cloned().unwrap_or_default();
        for next in edges.get(&last).into_iter().flatten() {
            if next == start {
                path.push(next.clone());
                return true;
            }
            if seen.insert(next.clone()) {
                path.push(next.clone());
                if walk(edges, start, path, seen) {
                    return true;
                }
                path.pop();
            }
        }
        false
    }
    walk(edges, start, &mut path, &mut seen).then_some(path)
}

#[test]
fn the_checker_finds_a_cycle_and_reads_grouped_paths() {
    let modules: BTreeSet<String> = ["a", "b", "c", "d"].map(String::from).into();
    let reexports = reexported("pub use d::{Thing, other::Deep};\n", &modules);
    assert_eq!(reexports.get("Thing").map(String::as_str), Some("d"));
    assert_eq!(reexports.get("Deep").map(String::as_str), Some("d"));
    assert_eq!(
        named("use crate::{Thing, a};", &modules, &reexports),
        ["a", "d"].map(String::from).into()
    );
    assert_eq!(
        named(
            "use crate::{\n    a::X,\n    b,\n}; let y = crate::c::f(); scenario::crate::a",
            &modules,
            &BTreeMap::new()
        ),
        ["a", "b", "c"].map(String::from).into()
    );
    let mut edges = BTreeMap::new();
    edges.insert("a".to_string(), BTreeSet::from(["b".to_string()]));
    edges.insert("b".to_string(), BTreeSet::from(["c".to_string()]));
    edges.insert("c".to_string(), BTreeSet::from(["a".to_string()]));
    assert_eq!(
        cycle_from(&edges, "a"),
        Some(["a", "b", "c", "a"].map(String::from).to_vec())
    );
    edges.insert("c".to_string(), BTreeSet::new());
    assert_eq!(cycle_from(&edges, "a"), None);
}

#[test]
fn no_two_modules_of_a_crate_import_each_other() {
    let mut cycles = Vec::new();
    for krate in CRATES {
        let edges = graph(krate);
        assert!(!edges.is_empty(), "{krate}: no modules found");
        if krate == "scenario" {
            // A known edge, so that the test cannot pass reading nothing.
            assert!(
                edges["simulate"].contains("population"),
                "scenario: simulate -> population not found"
            );
        }
        for module in edges.keys() {
            if let Some(c) = cycle_from(&edges, module) {
                cycles.push(format!("{krate}: {}", c.join(" -> ")));
            }
        }
    }
    assert!(cycles.is_empty(), "import circles:\n{}", cycles.join("\n"));
}

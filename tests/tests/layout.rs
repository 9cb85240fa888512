//! The code's layout: no two modules of a crate import each other, directly
//! or through others, at any level. A module is a file or a folder (its
//! `mod.rs`) under a crate's `src/`, or an inline `mod` inside one; an edge
//! is a `crate::`, `super::` or (in a folder's `mod.rs`) child-relative
//! path in its code, grouped forms too, comments and string literals left
//! out, re-exports (`pub use`) followed to the module that defines the
//! item. Test code counts.
//!
//! Each edge is read at every level: `sim::calibrate -> world::population`
//! is an edge `sim -> world` among the crate's rooms; `sim::calibrate ->
//! sim::simulate` is an edge `calibrate -> simulate` inside `sim`; and a
//! child naming its folder's own `mod.rs` is an edge to `(mod.rs)`. A cycle
//! at any level fails.

use crate::support::root;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

const CRATES: [&str; 6] = [
    "protocol",
    "net",
    "agent",
    "auctioneer",
    "scenario",
    "python",
];

type ModPath = Vec<String>;

/// The name a level's graph gives a folder module's own `mod.rs`.
const OWN: &str = "(mod.rs)";

/// `code` without comments and without the contents of string and char
/// literals (a `"{"` must not open a block, a `"crate::x"` is no edge).
fn code_only(text: &str) -> String {
    let b: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        let next = b.get(i + 1).copied();
        if c == '/' && next == Some('/') {
            while i < b.len() && b[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && next == Some('*') {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == '/' && b.get(i + 1) == Some(&'*') {
                    depth += 1;
                    i += 2;
                } else if b[i] == '*' && b.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if c == 'r'
            && (next == Some('"') || next == Some('#'))
            && !b[..i]
                .last()
                .is_some_and(|p| p.is_alphanumeric() || *p == '_')
        {
            let mut j = i + 1;
            let mut hashes = 0;
            while b.get(j) == Some(&'#') {
                hashes += 1;
                j += 1;
            }
            if b.get(j) != Some(&'"') {
                out.push(c);
                i += 1;
                continue;
            }
            j += 1;
            'raw: while j < b.len() {
                if b[j] == '"' && (1..=hashes).all(|k| b.get(j + k) == Some(&'#')) {
                    j += 1 + hashes;
                    break 'raw;
                }
                j += 1;
            }
            out.push_str("\"\"");
            i = j;
        } else if c == '"' {
            i += 1;
            while i < b.len() && b[i] != '"' {
                if b[i] == '\\' {
                    i += 1;
                }
                i += 1;
            }
            out.push_str("\"\"");
            i += 1;
        } else if c == '\'' && next == Some('\\') {
            i += 2;
            while i < b.len() && b[i] != '\'' {
                i += 1;
            }
            out.push_str("' '");
            i += 1;
        } else if c == '\'' && b.get(i + 2) == Some(&'\'') {
            out.push_str("' '");
            i += 3;
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

/// The paths a use tree names, from where `text` starts (just after a
/// `crate::`, say): `a::b` is one, `{a::X, b::{C, D}}` three, each split
/// into its segments. Stops at the first character no path goes on with.
fn use_tree(text: &str) -> Vec<Vec<String>> {
    fn tree(t: &[char], i: &mut usize, prefix: &[String], out: &mut Vec<Vec<String>>) {
        let mut path = prefix.to_vec();
        loop {
            while t.get(*i).is_some_and(|c| c.is_whitespace()) {
                *i += 1;
            }
            if t.get(*i) == Some(&'{') {
                *i += 1;
                loop {
                    tree(t, i, &path, out);
                    while t.get(*i).is_some_and(|c| c.is_whitespace()) {
                        *i += 1;
                    }
                    match t.get(*i) {
                        Some(',') => *i += 1,
                        Some('}') => {
                            *i += 1;
                            return;
                        }
                        _ => return,
                    }
                    while t.get(*i).is_some_and(|c| c.is_whitespace()) {
                        *i += 1;
                    }
                    if t.get(*i) == Some(&'}') {
                        *i += 1;
                        return;
                    }
                }
            }
            let start = *i;
            while t.get(*i).is_some_and(|c| c.is_alphanumeric() || *c == '_') {
                *i += 1;
            }
            if *i == start {
                break;
            }
            path.push(t[start..*i].iter().collect());
            if t.get(*i) == Some(&':') && t.get(*i + 1) == Some(&':') {
                *i += 2;
            } else {
                break;
            }
        }
        if path.len() > prefix.len() {
            out.push(path);
        }
    }
    let chars: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    tree(&chars, &mut 0, &[], &mut out);
    out
}

/// One crate's modules, their code, and what each re-exports.
#[derive(Default)]
struct Crate {
    /// Every module with a file of its own (`[]` is the root).
    modules: BTreeSet<ModPath>,
    /// Each file's module and its code.
    files: Vec<(ModPath, String)>,
    /// `(module, item)` to the absolute path the module's `pub use` names.
    reexports: BTreeMap<(ModPath, String), ModPath>,
}

impl Crate {
    fn read(src: &Path) -> Crate {
        let mut krate = Crate::default();
        fn walk(dir: &Path, at: &ModPath, krate: &mut Crate) {
            let mut entries: Vec<_> = std::fs::read_dir(dir)
                .expect("a source folder")
                .map(|e| e.expect("an entry").path())
                .collect();
            entries.sort();
            for path in entries {
                let name = path
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .expect("a name")
                    .to_string();
                let mut module = at.clone();
                if path.is_dir() {
                    // `src/bin/` holds other crates' roots.
                    if at.is_empty() && name == "bin" {
                        continue;
                    }
                    module.push(name);
                    walk(&path, &module, krate);
                } else if path.extension().is_some_and(|e| e == "rs") {
                    let root = at.is_empty() && (name == "lib" || name == "main");
                    if name != "mod" && !root {
                        module.push(name);
                    }
                    let text = std::fs::read_to_string(&path).expect("a source file");
                    krate.modules.insert(module.clone());
                    krate.files.push((module, code_only(&text)));
                }
            }
        }
        walk(src, &Vec::new(), &mut krate);
        let files = std::mem::take(&mut krate.files);
        for (module, code) in &files {
            for statement in code.split(';') {
                let Some(rest) = statement.trim().strip_prefix("pub use ") else {
                    continue;
                };
                for path in use_tree(rest) {
                    let absolute = krate.absolute(module, &path);
                    if let Some(item) = path.last() {
                        krate
                            .reexports
                            .insert((module.clone(), item.clone()), absolute);
                    }
                }
            }
        }
        krate.files = files;
        krate
    }

    /// A path as written in `module` made absolute: `crate::`, `super::`,
    /// `self::` or a child module's name first.
    fn absolute(&self, module: &ModPath, path: &[String]) -> ModPath {
        let mut at = module.clone();
        let mut rest = path;
        match rest.first().map(String::as_str) {
            Some("crate") => {
                at.clear();
                rest = &rest[1..];
            }
            Some("self") => rest = &rest[1..],
            _ => {}
        }
        while rest.first().map(String::as_str) == Some("super") {
            at.pop();
            rest = &rest[1..];
        }
        at.extend(rest.iter().cloned());
        at
    }

    /// The module an absolute path lands in: the deepest module on it, or
    /// the module a re-export on the way names.
    fn resolve(&self, path: &[String], depth: usize) -> ModPath {
        let mut at: ModPath = Vec::new();
        for segment in path {
            let mut next = at.clone();
            next.push(segment.clone());
            if self.modules.contains(&next) {
                at = next;
                continue;
            }
            if depth < 8 {
                if let Some(target) = self.reexports.get(&(at.clone(), segment.clone())) {
                    return self.resolve(target, depth + 1);
                }
            }
            break;
        }
        at
    }

    /// Every module each file's code names, as `(from, to)`.
    fn edges(&self) -> BTreeSet<(ModPath, ModPath)> {
        let mut out = BTreeSet::new();
        for (module, code) in &self.files {
            let children: BTreeSet<&str> = self
                .modules
                .iter()
                .filter(|m| m.len() == module.len() + 1 && m.starts_with(module))
                .map(|m| m[module.len()].as_str())
                .collect();
            // Inline modules (`mod tests { ... }`) open, by brace depth.
            let mut inline: Vec<(String, usize)> = Vec::new();
            let mut depth = 0usize;
            let chars: Vec<char> = code.chars().collect();
            let text: String = chars.iter().collect();
            let byte_at: Vec<usize> = text.char_indices().map(|(b, _)| b).collect();
            let mut pending_mod: Option<String> = None;
            let mut i = 0;
            while i < chars.len() {
                let c = chars[i];
                let boundary = i == 0 || !(chars[i - 1].is_alphanumeric() || chars[i - 1] == '_');
                if c == '{' {
                    depth += 1;
                    if let Some(name) = pending_mod.take() {
                        inline.push((name, depth));
                    }
                    i += 1;
                    continue;
                }
                if c == '}' {
                    if inline.last().is_some_and(|(_, d)| *d == depth) {
                        inline.pop();
                    }
                    depth = depth.saturating_sub(1);
                    i += 1;
                    continue;
                }
                if c == ';' {
                    pending_mod = None;
                }
                if !boundary || !(c.is_alphanumeric() || c == '_') {
                    i += 1;
                    continue;
                }
                let start = i;
                while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                    i += 1;
                }
                let word: String = chars[start..i].iter().collect();
                if word == "mod" {
                    let rest = &text[byte_at.get(i).copied().unwrap_or(text.len())..];
                    let name: String = rest
                        .trim_start()
                        .chars()
                        .take_while(|c| c.is_alphanumeric() || *c == '_')
                        .collect();
                    pending_mod = Some(name);
                    continue;
                }
                let preceded_by_path =
                    start >= 2 && chars[start - 1] == ':' && chars[start - 2] == ':';
                let relative = children.contains(word.as_str()) && !preceded_by_path;
                if !(word == "crate" || word == "super" || word == "self" || relative)
                    || preceded_by_path
                {
                    continue;
                }
                if !(chars.get(i) == Some(&':') && chars.get(i + 1) == Some(&':')) {
                    continue;
                }
                let mut here = module.clone();
                here.extend(inline.iter().map(|(n, _)| n.clone()));
                let after = &text[byte_at.get(i + 2).copied().unwrap_or(text.len())..];
                for path in use_tree(after) {
                    let mut written = vec![word.clone()];
                    written.extend(path);
                    let absolute = self.absolute(&here, &written);
                    let to = self.resolve(&absolute, 0);
                    if &to != module && !to.is_empty() {
                        out.insert((module.clone(), to));
                    }
                }
            }
        }
        out
    }
}

/// Each level's graph: for an edge `from -> to`, the children of their
/// deepest common module that hold each (`(mod.rs)` for that module's own
/// file), keyed by that module's path.
fn levels(
    edges: &BTreeSet<(ModPath, ModPath)>,
) -> BTreeMap<String, BTreeMap<String, BTreeSet<String>>> {
    let mut out: BTreeMap<String, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for (from, to) in edges {
        let common = from.iter().zip(to).take_while(|(a, b)| a == b).count();
        let side = |m: &ModPath| m.get(common).cloned().unwrap_or_else(|| OWN.to_string());
        let (a, b) = (side(from), side(to));
        if a == b {
            continue;
        }
        let level = if common == 0 {
            "(root)".to_string()
        } else {
            from[..common].join("::")
        };
        out.entry(level)
            .or_default()
            .entry(a)
            .or_default()
            .insert(b);
    }
    out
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

/// The circles of a crate, one line each.
fn circles(krate: &Crate) -> Vec<String> {
    let mut out = Vec::new();
    for (level, graph) in levels(&krate.edges()) {
        for module in graph.keys() {
            if let Some(c) = cycle_from(&graph, module) {
                out.push(format!("in {level}: {}", c.join(" -> ")));
            }
        }
    }
    out
}

fn strings(paths: &[&str]) -> ModPath {
    paths.iter().map(|s| s.to_string()).collect()
}

#[test]
fn the_checker_reads_trees_literals_reexports_and_inline_modules() {
    assert_eq!(
        use_tree("{a::X, b::{C, D}, e}; rest"),
        vec![
            strings(&["a", "X"]),
            strings(&["b", "C"]),
            strings(&["b", "D"]),
            strings(&["e"])
        ]
    );
    assert_eq!(use_tree("a::b::f(x)"), vec![strings(&["a", "b", "f"])]);
    assert_eq!(
        code_only("let s = \"crate::a {\"; // crate::b\nlet c = '{'; x /* crate::c */"),
        "let s = \"\"; \nlet c = ' '; x "
    );
    assert_eq!(code_only("r#\"crate::a\"# + f<'a>(b)"), "\"\" + f<'a>(b)");

    // A crate of four modules in two rooms: `one::a` names `two::b`
    // through the root's re-export, `two::b` names `one::a` from inside
    // an inline test module by `super::super::`, `two` names its child
    // `c` by a relative path.
    let mut krate = Crate::default();
    for m in [
        vec![],
        strings(&["one"]),
        strings(&["one", "a"]),
        strings(&["two"]),
        strings(&["two", "b"]),
        strings(&["two", "c"]),
    ] {
        krate.modules.insert(m);
    }
    krate.files = vec![
        (vec![], code_only("pub use two::b::Thing;")),
        (
            strings(&["one", "a"]),
            code_only("use crate::{Thing, one};"),
        ),
        (
            strings(&["two", "b"]),
            code_only("fn f() {}\nmod tests { use super::super::super::one::a::X; }"),
        ),
        (strings(&["two"]), code_only("use c::Y; fn g() { c::h() }")),
    ];
    krate.reexports.insert(
        (vec![], "Thing".to_string()),
        strings(&["two", "b", "Thing"]),
    );
    let edges = krate.edges();
    assert!(
        edges.contains(&(strings(&["one", "a"]), strings(&["two", "b"]))),
        "{edges:?}"
    );
    assert!(
        edges.contains(&(strings(&["two", "b"]), strings(&["one", "a"]))),
        "{edges:?}"
    );
    assert!(
        edges.contains(&(strings(&["two"]), strings(&["two", "c"]))),
        "{edges:?}"
    );
    // `crate::one` from `one::a` is its own room's file: an edge to
    // `(mod.rs)` inside `one`.
    assert!(
        edges.contains(&(strings(&["one", "a"]), strings(&["one"]))),
        "{edges:?}"
    );
    let found = circles(&krate);
    assert_eq!(
        found,
        vec![
            "in (root): one -> two -> one",
            "in (root): two -> one -> two"
        ]
    );

    let mut graph = BTreeMap::new();
    graph.insert("a".to_string(), BTreeSet::from(["b".to_string()]));
    graph.insert("b".to_string(), BTreeSet::from(["a".to_string()]));
    assert_eq!(cycle_from(&graph, "a"), Some(strings(&["a", "b", "a"])));
    graph.insert("b".to_string(), BTreeSet::new());
    assert_eq!(cycle_from(&graph, "a"), None);
}

#[test]
fn no_two_modules_of_a_crate_import_each_other() {
    let mut found = Vec::new();
    for name in CRATES {
        let krate = Crate::read(&root().join(name).join("src"));
        assert!(krate.modules.len() > 1, "{name}: no modules found");
        if name == "scenario" {
            // Known edges, so that the test cannot pass reading nothing.
            let edges = krate.edges();
            for (from, to) in [
                (&["sim", "simulate"][..], &["world", "population"][..]),
                (&["sim", "calibrate"][..], &["sim", "simulate"][..]),
            ] {
                assert!(
                    edges.contains(&(strings(from), strings(to))),
                    "scenario: {} -> {} not found",
                    from.join("::"),
                    to.join("::")
                );
            }
        }
        found.extend(circles(&krate).into_iter().map(|c| format!("{name}: {c}")));
    }
    assert!(found.is_empty(), "import circles:\n{}", found.join("\n"));
}

/// Each `.rs` file under `dir`, with its text.
fn files_under(dir: &Path) -> Vec<(std::path::PathBuf, String)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).expect("a source folder") {
            let path = entry.expect("an entry").path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let text = std::fs::read_to_string(&path).expect("a source file");
                out.push((path, text));
            }
        }
    }
    out.sort();
    out
}

/// The names of `words` that `code` (comments and literals left out) uses.
fn uses_of<'a>(code: &str, words: &[&'a str]) -> Vec<&'a str> {
    let code = code_only(code);
    words
        .iter()
        .copied()
        .filter(|w| {
            code.match_indices(w).any(|(at, _)| {
                let before = code[..at].chars().next_back();
                !before.is_some_and(|c| c.is_alphanumeric() || c == '_')
            })
        })
        .collect()
}

#[test]
fn the_checker_finds_a_word_outside_comments_and_strings() {
    let words = ["std::fs", "Instant"];
    assert_eq!(uses_of("use std::fs; // Instant", &words), vec!["std::fs"]);
    assert_eq!(
        uses_of("let s = \"Instant\"; let i = MyInstant;", &words),
        Vec::<&str>::new()
    );
}

/// `protocol` knows nothing of files, the clock or sessions, and only its
/// codec names bincode; the agent's pure modules touch no files, no clock,
/// no session and no global randomness (ARCHITECTURE.md's invariants of
/// both crates). Test code counts too.
#[test]
fn the_pure_modules_touch_no_files_clock_sessions_or_global_randomness() {
    const IMPURE: [&str; 11] = [
        "std::fs",
        "std::time",
        "Instant",
        "SystemTime",
        "std::io",
        "tokio",
        "zenoh",
        "net::",
        "rand::random",
        "rand::rng",
        "thread_rng",
    ];
    let mut found = Vec::new();
    let protocol = files_under(&root().join("protocol").join("src"));
    assert!(protocol.len() > 5, "protocol: no sources found");
    for (path, text) in &protocol {
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        let mut bad = uses_of(text, &IMPURE);
        if name != "codec.rs" {
            bad.extend(uses_of(text, &["bincode"]));
        }
        if !bad.is_empty() {
            found.push(format!("{}: {}", path.display(), bad.join(", ")));
        }
    }
    let pure = [
        "model", "solver", "belief", "learner", "patient", "card", "answer", "machine",
    ];
    for module in pure {
        let path = root()
            .join("agent")
            .join("src")
            .join(format!("{module}.rs"));
        let text = std::fs::read_to_string(&path).expect("a pure module of the agent");
        let bad = uses_of(&text, &IMPURE);
        if !bad.is_empty() {
            found.push(format!("{}: {}", path.display(), bad.join(", ")));
        }
    }
    assert!(
        found.is_empty(),
        "impure code in pure modules:\n{}",
        found.join("\n")
    );
}

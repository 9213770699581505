//! The server's layers, checked on its source, like core's
//! (`core/tests/layers.rs`): every module sits in one layer, a file's code
//! (its tests aside) names only modules of its own layer or below, and no
//! files name each other in a circle. The table is the one of
//! `server/src/lib.rs`'s module map and of ARCHITECTURE.md; a new module
//! must be placed in it.
//!
//! A file's module is its path (`api/audit.rs` is `api::audit`, a
//! `mod.rs` its folder's). What it names is every `crate::`, `super::` and
//! `self::` path, and in a `mod.rs` (or `lib.rs`) its own children by name.
//! A module naming its parent (a handler `super::AppState`) or a parent its
//! children (a router its handlers) is how Rust's folders work and no circle.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// The layers, bottom first. An entry is a top-level module or, where one
/// module holds two layers' work, a module path (`calibration::cli` is
/// `cabletwin calibrate`); a file belongs to its longest entry.
const LAYERS: &[(&str, &[&str])] = &[
    ("foundations", &["sync", "ticker"]),
    (
        "the loop and the plant",
        &["model", "pilot", "plant", "runtime"],
    ),
    ("services", &["journal", "goals", "calibration", "ops"]),
    ("transports", &["api", "opcua"]),
    ("commands", &["twin", "reports", "calibration::cli"]),
];

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// Every file of the library (not the binary's `main.rs`) by its module
/// path, and whether it is a folder's `mod.rs` (or `lib.rs`).
fn files() -> BTreeMap<String, (PathBuf, bool)> {
    let mut out = BTreeMap::new();
    let mut todo = vec![src()];
    while let Some(d) = todo.pop() {
        for e in fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                todo.push(p);
                continue;
            }
            if p.extension().is_none_or(|x| x != "rs") || p.ends_with("main.rs") {
                continue;
            }
            let rel = p.strip_prefix(src()).unwrap().with_extension("");
            let mut parts: Vec<String> = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            let folder = matches!(parts.last().map(String::as_str), Some("mod" | "lib"));
            if folder {
                parts.pop();
            }
            out.insert(parts.join("::"), (p, folder));
        }
    }
    out
}

/// A file's code without its comments and its test modules (a
/// `#[cfg(test)] mod` runs to the end of the file by this crate's habit);
/// a module declared for tests alone (`#[cfg(test)] mod x;`) is none.
fn code(path: &Path) -> String {
    let text = fs::read_to_string(path).unwrap();
    let end = text
        .match_indices("#[cfg(test)]")
        .find(|(i, m)| {
            let rest = text[i + m.len()..].trim_start();
            rest.starts_with("mod ") && !rest.lines().next().unwrap_or("").ends_with(';')
        })
        .map_or(text.len(), |(i, _)| i);
    text[..end]
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The paths a piece of code names from `crate`, `super` or `self`, each
/// as its segments after the keyword, with use-groups (`crate::{a, b::c}`)
/// split.
fn paths(code: &str) -> Vec<(&'static str, Vec<String>)> {
    let mut out = Vec::new();
    for kw in ["crate", "super", "self"] {
        let pat = format!("{kw}::");
        let mut at = 0;
        while let Some(i) = code[at..].find(&pat) {
            let start = at + i;
            at = start + pat.len();
            let before = code[..start].chars().next_back();
            if before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            let rest = &code[at..];
            if let Some(group) = rest.strip_prefix('{') {
                let mut depth = 1;
                let mut item = String::new();
                for c in group.chars() {
                    match c {
                        '{' => depth += 1,
                        '}' => depth -= 1,
                        _ => {}
                    }
                    if depth == 0 || (c == ',' && depth == 1) {
                        out.push((kw, segments(&item)));
                        item.clear();
                        if depth == 0 {
                            break;
                        }
                    } else {
                        item.push(c);
                    }
                }
            } else {
                out.push((kw, segments(rest)));
            }
        }
    }
    out
}

fn segments(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = s.trim_start();
    loop {
        let name: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        if name.is_empty() {
            break;
        }
        rest = &rest[name.len()..];
        let more = rest.starts_with("::") && !rest[2..].starts_with('{');
        out.push(name);
        if !more {
            break;
        }
        rest = &rest[2..];
    }
    out
}

/// The longest module among `modules` that `base::segs` starts with.
fn resolve(modules: &BTreeSet<String>, base: &[String], segs: &[String]) -> Option<String> {
    (1..=segs.len()).rev().find_map(|n| {
        let path: Vec<&str> = base
            .iter()
            .map(String::as_str)
            .chain(segs[..n].iter().map(String::as_str))
            .collect();
        let name = path.join("::");
        modules.contains(&name).then_some(name)
    })
}

/// Each file's module and the modules its code names.
fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let files = files();
    let modules: BTreeSet<String> = files.keys().cloned().collect();
    files
        .iter()
        .map(|(m, (path, folder))| {
            let own: Vec<String> = if m.is_empty() {
                Vec::new()
            } else {
                m.split("::").map(str::to_string).collect()
            };
            let c = code(path);
            let mut deps = BTreeSet::new();
            for (kw, segs) in paths(&c) {
                let (base, segs) = match kw {
                    "crate" => (Vec::new(), segs),
                    "self" => (own.clone(), segs),
                    _ => {
                        // `super::super::x` climbs twice.
                        let ups = 1 + segs.iter().take_while(|s| *s == "super").count();
                        let keep = own.len().saturating_sub(ups);
                        (own[..keep].to_vec(), segs[ups - 1..].to_vec())
                    }
                };
                if let Some(d) = resolve(&modules, &base, &segs) {
                    deps.insert(d);
                }
            }
            // A folder's module names its children by their bare names.
            if *folder {
                let prefix = if m.is_empty() {
                    String::new()
                } else {
                    format!("{m}::")
                };
                for child in modules.iter().filter(|x| {
                    x.strip_prefix(&prefix)
                        .is_some_and(|r| !r.is_empty() && !r.contains("::"))
                }) {
                    let name = &child[prefix.len()..];
                    let named = c.match_indices(&format!("{name}::")).any(|(i, _)| {
                        c[..i]
                            .chars()
                            .next_back()
                            .is_none_or(|b| !(b.is_ascii_alphanumeric() || b == '_' || b == ':'))
                    });
                    if named {
                        deps.insert(child.clone());
                    }
                }
            }
            deps.remove(m);
            (m.clone(), deps)
        })
        .collect()
}

/// The layer of a module: its longest entry's.
fn layer_of(module: &str) -> Option<usize> {
    LAYERS
        .iter()
        .enumerate()
        .flat_map(|(k, (_, entries))| entries.iter().map(move |e| (k, *e)))
        .filter(|(_, e)| module == *e || module.starts_with(&format!("{e}::")))
        .max_by_key(|(_, e)| e.len())
        .map(|(k, _)| k)
}

fn ancestor(of: &str, a: &str) -> bool {
    a.is_empty() || of.starts_with(&format!("{a}::"))
}

#[test]
fn every_module_is_in_a_layer() {
    let top: BTreeSet<String> = files()
        .keys()
        .filter(|m| !m.is_empty() && !m.contains("::"))
        .cloned()
        .collect();
    let lib = fs::read_to_string(src().join("lib.rs")).unwrap();
    for m in &top {
        let public = lib.contains(&format!("pub mod {m};"));
        assert!(
            layer_of(m).is_some() || !public,
            "the server's module `{m}` is in no layer of tests/layers.rs"
        );
    }
    for (_, entries) in LAYERS {
        for e in *entries {
            assert!(
                files().contains_key(*e),
                "tests/layers.rs names `{e}`, which is no module of the server"
            );
        }
    }
}

#[test]
fn no_module_names_one_above_it() {
    let mut wrong = Vec::new();
    for (m, deps) in graph() {
        let Some(own) = layer_of(&m) else { continue };
        for d in deps {
            if let Some(theirs) = layer_of(&d) {
                if theirs > own {
                    wrong.push(format!(
                        "`{m}` ({}) names `{d}` ({})",
                        LAYERS[own].0, LAYERS[theirs].0
                    ));
                }
            }
        }
    }
    assert!(wrong.is_empty(), "upward names:\n{}", wrong.join("\n"));
}

#[test]
fn no_files_name_each_other_in_a_circle() {
    let g: BTreeMap<String, BTreeSet<String>> = graph()
        .into_iter()
        .map(|(m, deps)| {
            let deps = deps
                .into_iter()
                .filter(|d| !ancestor(&m, d) && !ancestor(d, &m))
                .collect();
            (m, deps)
        })
        .collect();
    fn visit<'a>(
        m: &'a str,
        g: &'a BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<&'a str>,
        done: &mut BTreeSet<&'a str>,
    ) -> Option<Vec<String>> {
        if let Some(i) = path.iter().position(|p| *p == m) {
            let mut circle: Vec<String> = path[i..].iter().map(|s| s.to_string()).collect();
            circle.push(m.to_string());
            return Some(circle);
        }
        if done.contains(m) {
            return None;
        }
        path.push(m);
        for d in g.get(m).into_iter().flatten() {
            if let Some(c) = visit(d, g, path, done) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(m);
        None
    }
    let mut done = BTreeSet::new();
    for m in g.keys() {
        if let Some(c) = visit(m, &g, &mut Vec::new(), &mut done) {
            panic!("files naming each other in a circle: {}", c.join(" → "));
        }
    }
}

#[test]
fn the_graph_sees_what_files_name() {
    // The parser finds the names this test relies on, so a circle cannot
    // hide from it: the REST handlers name the operations layer, the
    // WebSocket names it too, and the twin names the transports.
    let g = graph();
    assert!(g["api::goals"].contains("ops"), "{:?}", g["api::goals"]);
    assert!(g["api::ws"].contains("ops"));
    assert!(g["twin"].contains("api"));
    assert!(g["opcua::nodes"].contains("opcua::methods"));
    assert!(g["api"].contains("api::goals"), "{:?}", g["api"]);
}

/// The functions that may answer with a `String` error: clap's value
/// parsers, which clap wants so (file, function).
const VALUE_PARSERS: &[(&str, &str)] = &[
    ("main.rs", "parse_plant"),
    ("calibration/cli.rs", "parse_parameter"),
    ("main.rs", "swing_tolerance"),
];

/// Every `Result<…, String>` in the server's source (the binary's too,
/// tests aside), as (file, line, the function it is in).
fn string_errors() -> Vec<(String, usize, String)> {
    let mut out = Vec::new();
    let mut todo = vec![src()];
    while let Some(dir) = todo.pop() {
        for entry in fs::read_dir(&dir).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                todo.push(p);
                continue;
            }
            if p.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let rel = p.strip_prefix(src()).unwrap().display().to_string();
            let text = code(&p);
            let mut function = String::new();
            for (i, line) in text.lines().enumerate() {
                if let Some(at) = line.find("fn ") {
                    let name: String = line[at + 3..]
                        .chars()
                        .take_while(|c| c.is_alphanumeric() || *c == '_')
                        .collect();
                    if !name.is_empty() {
                        function = name;
                    }
                }
                let compact: String = line.chars().filter(|c| !c.is_whitespace()).collect();
                if let Some(at) = compact.find("Result<") {
                    // The error type: what follows the last top-level comma.
                    let mut depth = 0;
                    let mut err_start = None;
                    let mut end = None;
                    for (k, c) in compact[at + 7..].char_indices() {
                        match c {
                            '<' | '(' | '[' => depth += 1,
                            '>' | ')' | ']' if depth == 0 => {
                                end = Some(k);
                                break;
                            }
                            '>' | ')' | ']' => depth -= 1,
                            ',' if depth == 0 => err_start = Some(k + 1),
                            _ => {}
                        }
                    }
                    if let (Some(s), Some(e)) = (err_start, end) {
                        if &compact[at + 7 + s..at + 7 + e] == "String" {
                            out.push((rel.clone(), i + 1, function.clone()));
                        }
                    }
                }
            }
        }
    }
    out
}

#[test]
fn errors_are_typed_outside_the_value_parsers() {
    let found = string_errors();
    // The search sees the value parsers, so it would see any other.
    for (file, f) in VALUE_PARSERS {
        assert!(
            found.iter().any(|(p, _, g)| p == file && g == f),
            "{file}: {f} not seen: {found:?}"
        );
    }
    let other: Vec<_> = found
        .iter()
        .filter(|(p, _, g)| !VALUE_PARSERS.contains(&(p.as_str(), g.as_str())))
        .collect();
    assert!(
        other.is_empty(),
        "a `Result<_, String>` outside clap's value parsers (give it an error type that names what is wrong): {other:?}"
    );
}

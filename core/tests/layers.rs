//! The core's layers, checked on its source: every top-level module sits in
//! one layer, and a module's code (its tests aside) names only modules of
//! its own layer or below, with no circle among them. The table is the one
//! of `core/src/lib.rs`'s module map; a new module must be placed in it.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// The layers, bottom first.
const LAYERS: &[(&str, &[&str])] = &[
    ("plain data", &["config", "payload"]),
    (
        "models",
        &["geometry", "plant", "winch", "sensors", "faults", "sim"],
    ),
    (
        "estimation, trajectories, control",
        &["estimator", "trajectory", "lqr", "control"],
    ),
    (
        "planning and the closed loop",
        &["planning", "closed_loop", "preview", "calibration"],
    ),
    ("experiments", &["experiments"]),
];

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// The top-level modules `lib.rs` declares.
fn declared() -> BTreeSet<String> {
    let lib = fs::read_to_string(src().join("lib.rs")).unwrap();
    lib.lines()
        .filter_map(|l| l.trim().strip_prefix("pub mod "))
        .map(|m| m.trim_end_matches(';').to_string())
        .collect()
}

fn files(module: &str) -> Vec<PathBuf> {
    let dir = src().join(module);
    if dir.is_dir() {
        let mut out = Vec::new();
        let mut todo = vec![dir];
        while let Some(d) = todo.pop() {
            for e in fs::read_dir(d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    todo.push(p);
                } else if p.extension().is_some_and(|x| x == "rs") {
                    out.push(p);
                }
            }
        }
        out.sort();
        out
    } else {
        vec![src().join(format!("{module}.rs"))]
    }
}

/// A file's code without its comments and its test modules (a
/// `#[cfg(test)] mod` runs to the end of the file by this crate's habit;
/// a file that is all tests, `tests.rs`, counts for nothing).
fn code(path: &Path) -> String {
    if path.file_name().is_some_and(|n| n == "tests.rs") {
        return String::new();
    }
    let text = fs::read_to_string(path).unwrap();
    let end = text
        .match_indices("#[cfg(test)]")
        .find(|(i, m)| text[i + m.len()..].trim_start().starts_with("mod "))
        .map_or(text.len(), |(i, _)| i);
    text[..end]
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The top-level modules a piece of code names: `crate::m` and each
/// `crate::{m, n::...}` group's first segments.
fn named(code: &str, modules: &BTreeSet<String>) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut rest = code;
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let body = &group[..group.find("};").unwrap_or(group.len())];
            let mut depth = 0;
            let mut start = 0;
            for (j, c) in body.char_indices().chain([(body.len(), ',')]) {
                match c {
                    '{' => depth += 1,
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        let first = body[start..j].trim().split("::").next().unwrap_or("");
                        out.insert(first.to_string());
                        start = j + 1;
                    }
                    _ => {}
                }
            }
        } else {
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            out.insert(name);
        }
    }
    out.retain(|m| modules.contains(m));
    out
}

fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let modules = declared();
    modules
        .iter()
        .map(|m| {
            let mut deps = BTreeSet::new();
            for f in files(m) {
                deps.extend(named(&code(&f), &modules));
            }
            deps.remove(m);
            (m.clone(), deps)
        })
        .collect()
}

fn layer_of(module: &str) -> Option<usize> {
    LAYERS.iter().position(|(_, ms)| ms.contains(&module))
}

#[test]
fn every_module_is_in_a_layer() {
    let declared = declared();
    for m in &declared {
        assert!(
            layer_of(m).is_some(),
            "core's module `{m}` is in no layer of tests/layers.rs"
        );
    }
    for (_, ms) in LAYERS {
        for m in *ms {
            assert!(
                declared.contains(*m),
                "tests/layers.rs names `{m}`, which lib.rs does not declare"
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
                        "`{m}` ({}) uses `{d}` ({})",
                        LAYERS[own].0, LAYERS[theirs].0
                    ));
                }
            }
        }
    }
    assert!(wrong.is_empty(), "upward imports:\n{}", wrong.join("\n"));
}

#[test]
fn no_import_circle() {
    let g = graph();
    // Depth-first search for a back edge, reporting the circle it closes.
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
        for d in &g[m] {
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
        if let Some(circle) = visit(m, &g, &mut Vec::new(), &mut done) {
            panic!("import circle: {}", circle.join(" -> "));
        }
    }
}

#[test]
fn the_reader_sees_crate_paths_and_groups() {
    let modules: BTreeSet<String> = ["a", "b", "c", "d"].map(String::from).into();
    let found = named(
        "use crate::a::X;\nuse crate::{b::{Y, Z}, c};\nfn f() { crate::d::g() }",
        &modules,
    );
    assert_eq!(found, modules);
    assert!(named("use crate::zz::Q;", &modules).is_empty());
}

//! The library's layering, checked rather than described: every module under `src/` is read,
//! each path it names (`crate::...`, `super::...`, grouped `use` lists included) is resolved to
//! the module it points at, and
//!
//! - a layer may use itself and the layers ranked below it, never one ranked above or beside
//!   it (`detect` and `rig` are side by side: neither sees the other);
//! - test code (after a module's `#[cfg(test)]`) obeys the same rule, except that it may take
//!   its data from the emulated rig, as a dev-dependency would;
//! - sibling modules (children of the same parent) do not import each other in a circle.
//!
//! The binary's `src/cli/` sits on top of everything and is not checked.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The layers from the bottom up; equal ranks are side by side.
const LAYERS: &[(&str, u32)] = &[
    ("util", 0),
    ("kin", 1),
    ("nn", 1),
    ("feed", 2),
    ("detect", 3),
    ("rig", 3),
    ("daemon", 4),
    ("bridge", 5),
    ("record", 5),
    ("offline", 5),
    ("tunnel", 5),
    ("bench", 6),
];

/// The layer test code may also take its data from.
const TEST_SOURCE_LAYER: &str = "rig";

fn rank(layer: &str) -> Option<u32> {
    LAYERS.iter().find(|(l, _)| *l == layer).map(|&(_, r)| r)
}

/// One module file: its path in the crate and its text split into product and test code.
struct Module {
    path: Vec<String>,
    file: PathBuf,
    product: String,
    test: String,
}

/// The module path of a file under `src/` (`detect/engine/mod.rs` is `detect::engine`).
fn module_path(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap_or_default();
    let stem = last.trim_end_matches(".rs");
    if stem != "mod" && stem != "lib" {
        parts.push(stem.to_string());
    }
    parts
}

fn read_modules(src: &Path) -> Vec<Module> {
    let mut out = Vec::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let p = entry.unwrap().path();
            let rel = p.strip_prefix(src).unwrap().to_path_buf();
            if rel.starts_with("cli") || rel == Path::new("main.rs") {
                continue;
            }
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "rs") {
                let text = std::fs::read_to_string(&p).unwrap();
                let (product, test) = match text.find("#[cfg(test)]") {
                    Some(i) => (text[..i].to_string(), text[i..].to_string()),
                    None => (text, String::new()),
                };
                out.push(Module {
                    path: module_path(&rel),
                    file: rel,
                    product,
                    test,
                });
            }
        }
    }
    out.sort_by(|a, b| a.path.cmp(&b.path));
    out
}

/// Text with comments removed (a doc comment's `crate::` link is a reference too, but one
/// that does not make a dependency).
fn code_only(text: &str) -> String {
    text.lines()
        .map(|l| match l.find("//") {
            Some(i) => &l[..i],
            None => l,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The paths a text names from `crate::` or `super::` (as written: `super` segments kept),
/// grouped `use` lists expanded.
fn named_paths(text: &str) -> Vec<Vec<String>> {
    let text = code_only(text);
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = |w: &str| text[i..].starts_with(w);
        let boundary = i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if boundary && (starts("crate::") || starts("super::")) {
            let (paths, end) = parse_path(&text, i, Vec::new());
            out.extend(paths);
            i = end.max(i + 1);
        } else {
            i += 1;
        }
    }
    out
}

/// Parses `a::b::{c, d::e}` from `at`, below `prefix`; returns the paths and where it ended.
fn parse_path(text: &str, at: usize, prefix: Vec<String>) -> (Vec<Vec<String>>, usize) {
    let b = text.as_bytes();
    let mut path = prefix;
    let mut i = at;
    loop {
        while i < b.len() && b[i].is_ascii_whitespace() {
            i += 1;
        }
        if i < b.len() && b[i] == b'{' {
            let mut out = Vec::new();
            i += 1;
            loop {
                while i < b.len() && (b[i].is_ascii_whitespace() || b[i] == b',') {
                    i += 1;
                }
                if i >= b.len() || b[i] == b'}' {
                    return (out, i + 1);
                }
                let (inner, end) = parse_path(text, i, path.clone());
                out.extend(inner);
                i = end;
                // Skip an `as name` and anything up to the next item.
                while i < b.len() && b[i] != b',' && b[i] != b'}' {
                    i += 1;
                }
            }
        }
        let start = i;
        while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
            i += 1;
        }
        if start == i {
            return (vec![path], i);
        }
        path.push(text[start..i].to_string());
        if text[i..].starts_with("::") {
            i += 2;
        } else {
            return (vec![path], i);
        }
    }
}

/// The module a named path points at: `crate` is the root, each `super` one level up from
/// the module `from` is (a `mod.rs` is its folder's module), then the longest prefix that is a
/// module.
fn resolve(
    from: &Module,
    named: &[String],
    modules: &BTreeSet<Vec<String>>,
) -> Option<Vec<String>> {
    let mut full: Vec<String> = match named.first().map(String::as_str) {
        Some("crate") => Vec::new(),
        Some("super") => from.path.clone(),
        _ => return None,
    };
    let mut rest = if named[0] == "crate" {
        &named[1..]
    } else {
        named
    };
    while rest.first().map(String::as_str) == Some("super") {
        full.pop();
        rest = &rest[1..];
    }
    full.extend(rest.iter().cloned());
    (0..=full.len())
        .rev()
        .map(|n| full[..n].to_vec())
        .find(|p| modules.contains(p))
}

/// Every rule broken by the modules' imports, as readable lines.
fn violations(modules: &[Module]) -> Vec<String> {
    let known: BTreeSet<Vec<String>> = modules.iter().map(|m| m.path.clone()).collect();
    let mut broken = Vec::new();
    // Sibling edges per parent: parent -> child -> children it imports.
    let mut siblings: BTreeMap<Vec<String>, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for m in modules {
        let Some(layer) = m.path.first() else {
            continue;
        };
        let Some(own) = rank(layer) else {
            broken.push(format!(
                "src/{}: layer `{layer}` is not in LAYERS",
                m.file.display()
            ));
            continue;
        };
        for (code, is_test) in [(&m.product, false), (&m.test, true)] {
            for named in named_paths(code) {
                let Some(target) = resolve(m, &named, &known) else {
                    continue;
                };
                let Some(to) = target.first() else {
                    continue;
                };
                let Some(theirs) = rank(to) else {
                    continue;
                };
                let allowed = to == layer
                    || theirs < own
                    || (is_test && to == TEST_SOURCE_LAYER && theirs <= own);
                if !allowed {
                    broken.push(format!(
                        "src/{}: {} code uses `{}` (layer `{to}`, rank {theirs}) from layer `{layer}` (rank {own})",
                        m.file.display(),
                        if is_test { "test" } else { "product" },
                        target.join("::"),
                    ));
                }
                if is_test {
                    continue;
                }
                let common = m
                    .path
                    .iter()
                    .zip(&target)
                    .take_while(|(a, b)| a == b)
                    .count();
                if m.path.len() > common && target.len() > common {
                    siblings
                        .entry(m.path[..common].to_vec())
                        .or_default()
                        .entry(m.path[common].clone())
                        .or_default()
                        .insert(target[common].clone());
                }
            }
        }
    }
    for (parent, edges) in &siblings {
        for cycle in cycles(edges) {
            broken.push(format!(
                "modules under `{}` import each other in a circle: {}",
                if parent.is_empty() {
                    "crate".to_string()
                } else {
                    parent.join("::")
                },
                cycle.join(" -> ")
            ));
        }
    }
    broken
}

/// The cycles of a small directed graph, each once, as the path that closes it.
fn cycles(edges: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    let mut found = BTreeSet::new();
    for start in edges.keys() {
        let mut stack = vec![(start.clone(), vec![start.clone()])];
        while let Some((node, path)) = stack.pop() {
            for next in edges.get(&node).into_iter().flatten() {
                if next == start {
                    let mut c = path.clone();
                    // One representative per cycle: rotated to its smallest name.
                    let min = c.iter().enumerate().min_by_key(|(_, n)| *n).unwrap().0;
                    c.rotate_left(min);
                    c.push(c[0].clone());
                    found.insert(c);
                } else if !path.contains(next) {
                    let mut p = path.clone();
                    p.push(next.clone());
                    stack.push((next.clone(), p));
                }
            }
        }
    }
    found.into_iter().collect()
}

#[test]
fn every_layer_uses_only_the_layers_below_it_and_no_modules_import_in_a_circle() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let modules = read_modules(&src);
    assert!(modules.len() > 80, "{} modules read", modules.len());
    let broken = violations(&modules);
    assert!(broken.is_empty(), "layering broken:\n{}", broken.join("\n"));
}

/// The check itself: a back-import, a side import, a test's rig data, `super` resolution and
/// a circle between siblings, on modules made up for the purpose.
#[test]
fn the_layering_check_catches_back_imports_side_imports_and_circles() {
    let module = |path: &str, file: &str, product: &str, test: &str| Module {
        path: path.split("::").map(String::from).collect(),
        file: PathBuf::from(file),
        product: product.into(),
        test: test.into(),
    };
    let modules = vec![
        module("kin", "kin/mod.rs", "", ""),
        module("kin::fk", "kin/fk.rs", "use super::super::daemon::X;", ""),
        module(
            "feed",
            "feed/mod.rs",
            "// a link to [`crate::daemon`] is no import",
            "",
        ),
        module(
            "detect",
            "detect/mod.rs",
            "use crate::{feed::Row, kin::{fk::Chain, RobotModel}};",
            "use crate::rig::emulator::healthy_samples;",
        ),
        module("detect::a", "detect/a.rs", "use super::b::Thing;", ""),
        module(
            "detect::b",
            "detect/b.rs",
            "use crate::detect::a::Other;",
            "",
        ),
        module("rig", "rig/mod.rs", "use crate::detect::Engine;", ""),
        module(
            "rig::emulator",
            "rig/emulator.rs",
            "",
            "use crate::daemon::Daemon;",
        ),
        module("daemon", "daemon/mod.rs", "use crate::detect::{a, b};", ""),
    ];
    let broken = violations(&modules);
    let has = |needle: &str| broken.iter().any(|b| b.contains(needle));
    assert!(
        has("src/kin/fk.rs: product code uses `daemon`"),
        "{broken:#?}"
    );
    assert!(
        has("src/rig/mod.rs: product code uses `detect`"),
        "{broken:#?}"
    );
    assert!(
        has("src/rig/emulator.rs: test code uses `daemon`"),
        "{broken:#?}"
    );
    assert!(has(
        "under `detect` import each other in a circle: a -> b -> a"
    ));
    // kin's back-import closes a circle through the layers as well.
    assert!(has(
        "under `crate` import each other in a circle: daemon -> detect -> kin -> daemon"
    ));
    assert_eq!(broken.len(), 5, "nothing else is flagged: {broken:#?}");
}

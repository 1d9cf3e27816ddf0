//! The project's layering, checked on what Cargo builds rather than on the text:
//!
//! - **Crates.** Every package of the workspace has a rank in the layer table
//!   (`[workspace.metadata.layers]` of the top-level `Cargo.toml`, the one place it is
//!   written), and each depends only on packages ranked below it. Packages of one rank are side
//!   by side and do not see each other. Test code may also take its data from the crates named
//!   `test_sources` (a dev-dependency), where that closes no circle. The table is read from
//!   `cargo metadata`, so a dependency that Cargo would build is a dependency here.
//! - **Modules.** Inside every crate (the binary and `jointwatch-ipc` included), the modules
//!   that share a parent do not import each other in a circle. This part reads the sources:
//!   each path a module names from `crate::` or `super::` (grouped `use` lists included,
//!   comments and strings left out) is resolved to the module it points at.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

/// One package as `cargo metadata` gives it: its name, the directory of its manifest and its
/// dependencies inside the workspace (name, whether only for tests).
struct Package {
    name: String,
    dir: PathBuf,
    deps: Vec<(String, bool)>,
}

/// The workspace's packages and its layer table (rank by name, and the test sources).
struct Workspace {
    packages: Vec<Package>,
    ranks: BTreeMap<String, usize>,
    test_sources: BTreeSet<String>,
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn workspace() -> Workspace {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(root())
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: Value = serde_json::from_slice(&out.stdout).expect("cargo metadata gives JSON");
    parse_workspace(&meta)
}

fn parse_workspace(meta: &Value) -> Workspace {
    let layers = &meta["metadata"]["layers"];
    let mut ranks = BTreeMap::new();
    for (rank, names) in layers["ranks"]
        .as_array()
        .expect("layers.ranks")
        .iter()
        .enumerate()
    {
        for name in names.as_array().expect("a rank is a list of crates") {
            let name = name.as_str().expect("a crate name").to_string();
            assert!(
                ranks.insert(name.clone(), rank).is_none(),
                "{name} ranked twice"
            );
        }
    }
    let test_sources = layers["test_sources"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|v| v.as_str().map(String::from))
                .collect()
        })
        .unwrap_or_default();
    let packages = meta["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .map(|p| Package {
            name: p["name"].as_str().unwrap().to_string(),
            dir: PathBuf::from(p["manifest_path"].as_str().unwrap())
                .parent()
                .unwrap()
                .to_path_buf(),
            deps: p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|d| d["path"].is_string())
                .map(|d| {
                    let name = d["name"].as_str().unwrap().to_string();
                    (name, d["kind"].as_str() == Some("dev"))
                })
                .collect(),
        })
        .collect();
    Workspace {
        packages,
        ranks,
        test_sources,
    }
}

/// Whether `from` reaches `to` over normal dependencies.
fn reaches(ws: &Workspace, from: &str, to: &str) -> bool {
    let mut stack = vec![from.to_string()];
    let mut seen = BTreeSet::new();
    while let Some(n) = stack.pop() {
        if n == to {
            return true;
        }
        if !seen.insert(n.clone()) {
            continue;
        }
        if let Some(p) = ws.packages.iter().find(|p| p.name == n) {
            stack.extend(p.deps.iter().filter(|d| !d.1).map(|d| d.0.clone()));
        }
    }
    false
}

/// Every rule the crates' dependencies break, as readable lines.
fn crate_violations(ws: &Workspace) -> Vec<String> {
    let mut broken = Vec::new();
    let names: BTreeSet<&str> = ws.packages.iter().map(|p| p.name.as_str()).collect();
    for name in ws.ranks.keys() {
        if !names.contains(name.as_str()) {
            broken.push(format!(
                "{name} is in the layer table but not in the workspace"
            ));
        }
    }
    for p in &ws.packages {
        let Some(&own) = ws.ranks.get(&p.name) else {
            broken.push(format!("{} has no rank in the layer table", p.name));
            continue;
        };
        for (dep, dev) in &p.deps {
            let Some(&theirs) = ws.ranks.get(dep) else {
                continue;
            };
            let test_source = *dev && ws.test_sources.contains(dep) && !reaches(ws, dep, &p.name);
            if theirs >= own && !test_source {
                broken.push(format!(
                    "{} (rank {own}) depends on {dep} (rank {theirs}){}",
                    p.name,
                    if *dev { " for its tests" } else { "" }
                ));
            }
        }
    }
    broken
}

/// One module file: its path in its crate and its code (comments and strings blanked).
struct Module {
    path: Vec<String>,
    code: String,
}

/// The module path of a file below a crate's root directory (`engine/mod.rs` is `engine`,
/// the root `lib.rs` or `main.rs` is the crate).
fn module_path(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap_or_default();
    let stem = last.trim_end_matches(".rs");
    if !(stem == "mod" || (parts.is_empty() && (stem == "lib" || stem == "main"))) {
        parts.push(stem.to_string());
    }
    parts
}

/// The modules of the crate whose root file is `root_file`: that file and the folders of the
/// modules it declares (so the binary's `src/main.rs` takes in `src/cli/` and not the layers'
/// crates beside it).
fn read_crate(root_file: &Path) -> Vec<Module> {
    let dir = root_file.parent().unwrap();
    let text = std::fs::read_to_string(root_file).unwrap();
    let mut out = vec![Module {
        path: Vec::new(),
        code: code_only(&text),
    }];
    let mut stack: Vec<PathBuf> = declared_modules(&text)
        .into_iter()
        .flat_map(|m| [dir.join(&m), dir.join(format!("{m}.rs"))])
        .filter(|p| p.exists())
        .collect();
    while let Some(p) = stack.pop() {
        if p.is_dir() {
            for entry in std::fs::read_dir(&p).unwrap() {
                stack.push(entry.unwrap().path());
            }
        } else if p.extension().is_some_and(|e| e == "rs") {
            let text = std::fs::read_to_string(&p).unwrap();
            out.push(Module {
                path: module_path(p.strip_prefix(dir).unwrap()),
                code: code_only(&text),
            });
        }
    }
    out.sort_by(|a, b| a.path.cmp(&b.path));
    out
}

/// The names of the `mod name;` lines of a root file.
fn declared_modules(text: &str) -> Vec<String> {
    text.lines()
        .filter_map(|l| {
            let l = l.trim_start();
            let l = l.strip_prefix("pub ").unwrap_or(l);
            let name = l.strip_prefix("mod ")?.strip_suffix(';')?;
            Some(name.trim().to_string())
        })
        .collect()
}

/// Text with comments and string literals blanked: a doc link `[crate::x]` or a message
/// naming `crate::x` makes no dependency.
fn code_only(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars().peekable();
    let (mut in_string, mut in_line_comment, mut block_depth) = (false, false, 0usize);
    while let Some(c) = chars.next() {
        let next = chars.peek().copied();
        if in_line_comment {
            in_line_comment = c != '\n';
            out.push(if c == '\n' { '\n' } else { ' ' });
        } else if block_depth > 0 {
            if c == '*' && next == Some('/') {
                block_depth -= 1;
                chars.next();
            } else if c == '/' && next == Some('*') {
                block_depth += 1;
                chars.next();
            }
            out.push(if c == '\n' { '\n' } else { ' ' });
        } else if in_string {
            if c == '\\' {
                chars.next();
            } else if c == '"' {
                in_string = false;
            }
            out.push(' ');
        } else if c == '/' && next == Some('/') {
            in_line_comment = true;
            out.push(' ');
        } else if c == '/' && next == Some('*') {
            block_depth = 1;
            chars.next();
            out.push(' ');
        } else if c == '"' {
            in_string = true;
            out.push(' ');
        } else if c == '\'' && next == Some('"') {
            // The character literal '"'.
            out.push_str("   ");
            chars.next();
            chars.next();
        } else {
            out.push(c);
        }
    }
    out
}

/// The paths a module's code names from `crate::` or `super::` (as written: `super` segments
/// kept), grouped `use` lists expanded.
fn named_paths(code: &str) -> Vec<Vec<String>> {
    let b = code.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = |w: &str| code[i..].starts_with(w);
        let boundary = i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if boundary && (starts("crate::") || starts("super::")) {
            let (paths, end) = parse_path(code, i, Vec::new());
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
/// the module `from` is, then the longest prefix that is a module.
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

/// The circles among sibling modules of one crate, as readable lines. Test code (after a
/// module's first `#[cfg(test)]`) reaches into its parent by design and is left out.
fn module_circles(crate_name: &str, modules: &[Module]) -> Vec<String> {
    let known: BTreeSet<Vec<String>> = modules.iter().map(|m| m.path.clone()).collect();
    // Sibling edges per parent: parent -> child -> children it imports.
    let mut siblings: BTreeMap<Vec<String>, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for m in modules {
        let product = m.code.split("#[cfg(test)]").next().unwrap_or_default();
        for named in named_paths(product) {
            let Some(target) = resolve(m, &named, &known) else {
                continue;
            };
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
    let mut broken = Vec::new();
    for (parent, edges) in &siblings {
        for cycle in cycles(edges) {
            let mut at = vec![crate_name.to_string()];
            at.extend(parent.iter().cloned());
            broken.push(format!(
                "modules under `{}` import each other in a circle: {}",
                at.join("::"),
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

/// The root files of a package's library and binary (a layer crate's `lib.rs` sits beside
/// its manifest, `jointwatch-ipc`'s under `src/`).
fn root_files(p: &Package) -> Vec<PathBuf> {
    ["lib.rs", "src/lib.rs", "src/main.rs"]
        .map(|f| p.dir.join(f))
        .into_iter()
        .filter(|f| f.exists())
        .collect()
}

#[test]
fn every_crate_depends_only_on_the_layers_below_it_and_no_modules_import_in_a_circle() {
    let ws = workspace();
    assert!(ws.packages.len() >= 14, "{} packages", ws.packages.len());
    let mut broken = crate_violations(&ws);
    let mut read = 0;
    for p in &ws.packages {
        for root_file in root_files(p) {
            let modules = read_crate(&root_file);
            read += modules.len();
            broken.extend(module_circles(&p.name, &modules));
        }
    }
    assert!(read > 180, "{read} modules read");
    assert!(broken.is_empty(), "layering broken:\n{}", broken.join("\n"));
}

/// The checks themselves, on a made-up workspace and made-up modules: a dependency up a rank,
/// one beside it, a test source that is allowed and one that would close a circle, a crate
/// with no rank, and a circle of siblings that only a `super` path or a grouped `use` shows
/// (a `crate::` path inside a comment or a string is no import).
#[test]
fn the_layering_check_catches_back_and_side_dependencies_and_circles() {
    let meta = serde_json::json!({
        "metadata": {"layers": {
            "ranks": [["a"], ["b", "c"], ["d"]],
            "test_sources": ["c", "d"],
        }},
        "packages": [
            {"name": "a", "manifest_path": "/w/a/Cargo.toml", "dependencies": [
                {"name": "b", "kind": null, "path": "/w/b"}]},
            {"name": "b", "manifest_path": "/w/b/Cargo.toml", "dependencies": [
                {"name": "c", "kind": "dev", "path": "/w/c"},
                {"name": "d", "kind": "dev", "path": "/w/d"},
                {"name": "serde", "kind": null}]},
            {"name": "c", "manifest_path": "/w/c/Cargo.toml", "dependencies": []},
            {"name": "d", "manifest_path": "/w/d/Cargo.toml", "dependencies": [
                {"name": "b", "kind": null, "path": "/w/b"},
                {"name": "c", "kind": null, "path": "/w/c"}]},
            {"name": "e", "manifest_path": "/w/e/Cargo.toml", "dependencies": []},
        ],
    });
    let broken = crate_violations(&parse_workspace(&meta));
    let want = [
        "a (rank 0) depends on b (rank 1)",
        "b (rank 1) depends on d (rank 2) for its tests",
        "e has no rank in the layer table",
    ];
    assert_eq!(
        broken, want,
        "c for b's tests is allowed: c does not reach b"
    );

    let module = |path: &str, code: &str| Module {
        path: path
            .split("::")
            .filter(|s| !s.is_empty())
            .map(String::from)
            .collect(),
        code: code_only(code),
    };
    let modules = vec![
        module("", ""),
        module("x", "use super::y::Z;"),
        module("y", "use crate::{w::V, x::Q};"),
        module(
            "w",
            "// use crate::y::Z;\nlet s = \"crate::y::Z\";\n#[cfg(test)]\nuse crate::y::T;",
        ),
        module("x::p", "use super::q::A;"),
        module("x::q", "use super::super::x::p::B;"),
    ];
    let circles = module_circles("k", &modules);
    let want = [
        "modules under `k` import each other in a circle: x -> y -> x",
        "modules under `k::x` import each other in a circle: p -> q -> p",
    ];
    assert_eq!(circles, want, "the comment and the string are no imports");
}

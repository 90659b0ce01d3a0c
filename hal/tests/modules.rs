//! hal's modules import one another without a circle (ARCHITECTURE.md): a
//! module's code (not its comments) names `crate::MODULE` or, through the
//! crate root's re-exports, an item defined in another module; the graph
//! of those names must be acyclic.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

const SRC: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/src");

/// Each top-level module's code, comments stripped (`session/report.rs`
/// belongs to `session`).
fn modules() -> BTreeMap<String, String> {
    fn walk(dir: &Path, top: Option<&str>, out: &mut BTreeMap<String, String>) {
        for entry in std::fs::read_dir(dir).unwrap().flatten() {
            let path = entry.path();
            let name = path.file_stem().unwrap().to_str().unwrap().to_string();
            let module = top.map(str::to_string).unwrap_or_else(|| name.clone());
            if path.is_dir() {
                walk(&path, Some(&module), out);
            } else if path.extension().is_some_and(|e| e == "rs") && module != "lib" {
                let text = std::fs::read_to_string(&path).unwrap();
                let code: String = text
                    .lines()
                    .map(|l| l.split("//").next().unwrap_or(""))
                    .collect::<Vec<_>>()
                    .join("\n");
                out.entry(module).or_default().push_str(&code);
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(Path::new(SRC), None, &mut out);
    out
}

/// The crate root's re-exports, `pub use module::{A, B}`: which module
/// each re-exported name comes from.
fn reexports() -> BTreeMap<String, String> {
    let lib = std::fs::read_to_string(Path::new(SRC).join("lib.rs")).unwrap();
    let mut out = BTreeMap::new();
    for item in lib.split("pub use ").skip(1) {
        let item = item.split(';').next().unwrap();
        let Some((module, names)) = item.split_once("::") else {
            continue;
        };
        let names = names.trim().trim_start_matches('{').trim_end_matches('}');
        for name in names.split(',') {
            let name = name.trim();
            if !name.is_empty() {
                out.insert(name.to_string(), module.trim().to_string());
            }
        }
    }
    out
}

fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let modules = modules();
    let reexports = reexports();
    let mut graph = BTreeMap::new();
    for (module, code) in &modules {
        let mut uses = BTreeSet::new();
        for other in modules.keys().filter(|m| *m != module) {
            if code.contains(&format!("crate::{other}")) {
                uses.insert(other.clone());
            }
        }
        // `use crate::{A, B}` and `crate::A`: the module A comes from.
        for (name, from) in &reexports {
            if from == module {
                continue;
            }
            let named = code.match_indices(name.as_str()).any(|(at, _)| {
                let before = &code[..at];
                let boundary_before = !before
                    .chars()
                    .last()
                    .is_some_and(|c| c.is_alphanumeric() || c == '_');
                let after = code[at + name.len()..].chars().next();
                let boundary_after = !after.is_some_and(|c| c.is_alphanumeric() || c == '_');
                // Only names imported from the crate root count.
                let imported_from_root = before.trim_end().ends_with("crate::")
                    || before
                        .rfind("use crate::{")
                        .is_some_and(|u| !before[u..].contains('}'));
                boundary_before && boundary_after && imported_from_root
            });
            if named {
                uses.insert(from.clone());
            }
        }
        graph.insert(module.clone(), uses);
    }
    graph
}

/// A cycle through `start`, if there is one.
fn cycle(graph: &BTreeMap<String, BTreeSet<String>>, start: &str) -> Option<Vec<String>> {
    fn dfs(
        graph: &BTreeMap<String, BTreeSet<String>>,
        at: &str,
        start: &str,
        path: &mut Vec<String>,
        seen: &mut BTreeSet<String>,
    ) -> bool {
        for next in graph.get(at).into_iter().flatten() {
            if next == start {
                path.push(next.clone());
                return true;
            }
            if seen.insert(next.clone()) {
                path.push(next.clone());
                if dfs(graph, next, start, path, seen) {
                    return true;
                }
                path.pop();
            }
        }
        false
    }
    let mut path = vec![start.to_string()];
    let mut seen = BTreeSet::new();
    dfs(graph, start, start, &mut path, &mut seen).then_some(path)
}

#[test]
fn no_module_of_hal_imports_itself_through_others() {
    let graph = graph();
    assert!(graph.len() > 15, "the modules were found: {graph:?}");
    // What the contract's leaves import: nothing of the crate's but each
    // other's leaves.
    assert!(graph["params"].is_empty(), "{:?}", graph["params"]);
    assert!(
        !graph["profile"].contains("registry"),
        "{:?}",
        graph["profile"]
    );
    assert!(
        !graph["profile"].contains("dynamic"),
        "{:?}",
        graph["profile"]
    );
    for module in graph.keys() {
        if let Some(path) = cycle(&graph, module) {
            panic!("an import circle in hal: {}", path.join(" -> "));
        }
    }
}

#[test]
fn the_check_finds_a_circle_where_there_is_one() {
    let mut graph = graph();
    graph
        .get_mut("plugin")
        .unwrap()
        .insert("registry".to_string());
    let path = cycle(&graph, "plugin").expect("registry uses plugin, so a circle");
    assert_eq!(path.first(), path.last());
}

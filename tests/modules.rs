//! No crate of the workspace has modules that import one another in a
//! circle (ARCHITECTURE.md). In each crate, and inside each folder of one,
//! the modules side by side (`hal/src/record/`, `hal/src/run/`, a file
//! beside them) form a graph whose edges are what a module's code (not its
//! comments) names: `crate::PATH::MODULE` or `super::MODULE` of a sibling,
//! or, through the crate root's re-exports, an item a sibling defines. The
//! graph of every such set of siblings must be acyclic. A file's unit-test
//! module, at its end, is left out: a test may use what it tests with.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// The workspace's crates, by their `src/` folder: the root and every
/// member the root's manifest lists.
fn crates() -> Vec<PathBuf> {
    let manifest = std::fs::read_to_string(Path::new(ROOT).join("Cargo.toml")).unwrap();
    let members = manifest
        .split("members = [")
        .nth(1)
        .and_then(|m| m.split(']').next())
        .expect("the workspace's members");
    let mut out = vec![Path::new(ROOT).join("src")];
    for member in members.split(',') {
        let member = member.trim().trim_matches('"');
        if !member.is_empty() {
            out.push(Path::new(ROOT).join(member).join("src"));
        }
    }
    out
}

/// Code without comments and unit tests: what follows `//` on a line is
/// dropped (doc comments cite paths that are not imports), and so is a
/// file's unit-test module, `#[cfg(test)] mod tests` at its end, which may
/// use anything of its crate to build its cases.
fn code_of(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let code = match text.find("#[cfg(test)]\nmod tests {") {
        Some(at) => &text[..at],
        None => &text,
    };
    code.lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
}

/// One module: its name among its siblings and the code of every file
/// under it (a folder's files belong to it).
struct Module {
    name: String,
    code: String,
}

fn all_code(path: &Path) -> String {
    if path.is_dir() {
        let mut entries: Vec<_> = std::fs::read_dir(path).unwrap().flatten().collect();
        entries.sort_by_key(|e| e.path());
        entries.iter().map(|e| all_code(&e.path())).collect()
    } else if path.extension().is_some_and(|e| e == "rs") {
        code_of(path)
    } else {
        String::new()
    }
}

/// The modules side by side in `dir` (its `mod.rs` or `lib.rs`, which
/// declares them, left out), a file `NAME.rs` and a folder `NAME/` being
/// one module.
fn siblings(dir: &Path) -> Vec<Module> {
    let mut by_name: BTreeMap<String, String> = BTreeMap::new();
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        let Some(stem) = path.file_stem().and_then(|s| s.to_str()) else {
            continue;
        };
        let is_rs = path.extension().is_some_and(|e| e == "rs");
        if !(path.is_dir() || is_rs) || ["mod", "lib", "main"].contains(&stem) {
            continue;
        }
        by_name
            .entry(stem.to_string())
            .or_default()
            .push_str(&all_code(&path));
    }
    by_name
        .into_iter()
        .map(|(name, code)| Module { name, code })
        .collect()
}

/// The crate root's re-exports, `pub use module::...::{A, B}` and `pub use
/// module::...::A`: which top-level module each name comes from.
fn reexports(src: &Path) -> BTreeMap<String, String> {
    let Ok(lib) = std::fs::read_to_string(src.join("lib.rs")) else {
        return BTreeMap::new();
    };
    let mut out = BTreeMap::new();
    for item in lib.split("pub use ").skip(1) {
        let item = item.split(';').next().unwrap();
        let Some((module, rest)) = item.split_once("::") else {
            continue;
        };
        let names = match rest.rsplit_once("::") {
            Some((_, last)) => last,
            None => rest,
        };
        let names = names.trim().trim_start_matches('{').trim_end_matches('}');
        for name in names.split(',') {
            let name = name.trim().rsplit(" as ").next().unwrap_or("").trim();
            if !name.is_empty() && !name.contains(':') {
                out.insert(name.to_string(), module.trim().to_string());
            }
        }
    }
    out
}

fn names_at(code: &str, name: &str, accept: impl Fn(&str) -> bool) -> bool {
    code.match_indices(name).any(|(at, _)| {
        let before = &code[..at];
        let after = code[at + name.len()..].chars().next();
        let boundary_before = !before
            .chars()
            .last()
            .is_some_and(|c| c.is_alphanumeric() || c == '_');
        let boundary_after = !after.is_some_and(|c| c.is_alphanumeric() || c == '_');
        boundary_before && boundary_after && accept(before)
    })
}

/// The graph of the modules side by side in `dir`, `prefix` being their
/// path from the crate root (`crate::run::`).
fn graph(
    dir: &Path,
    prefix: &str,
    reexports: &BTreeMap<String, String>,
) -> BTreeMap<String, BTreeSet<String>> {
    let modules = siblings(dir);
    let mut graph = BTreeMap::new();
    for module in &modules {
        let mut uses = BTreeSet::new();
        for other in modules.iter().filter(|m| m.name != module.name) {
            let path = format!("{prefix}{}", other.name);
            let named = names_at(&module.code, &path, |_| true)
                || names_at(&module.code, &format!("super::{}", other.name), |_| {
                    prefix != "crate::"
                });
            if named {
                uses.insert(other.name.clone());
            }
        }
        // At the crate's top: `use crate::{A, B}` and `crate::A`, the
        // module A comes from.
        if prefix == "crate::" {
            for (name, from) in reexports {
                if *from == module.name || !modules.iter().any(|m| m.name == *from) {
                    continue;
                }
                let named = names_at(&module.code, name, |before| {
                    before.trim_end().ends_with("crate::")
                        || before
                            .rfind("use crate::{")
                            .is_some_and(|u| !before[u..].contains('}'))
                });
                if named {
                    uses.insert(from.clone());
                }
            }
        }
        graph.insert(module.name.clone(), uses);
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

/// Every folder of modules under `src` with its path from the crate root.
fn folders(src: &Path) -> Vec<(PathBuf, String)> {
    fn walk(dir: &Path, prefix: String, out: &mut Vec<(PathBuf, String)>) {
        out.push((dir.to_path_buf(), prefix.clone()));
        let mut entries: Vec<_> = std::fs::read_dir(dir).unwrap().flatten().collect();
        entries.sort_by_key(|e| e.path());
        for entry in entries {
            let path = entry.path();
            if path.is_dir() {
                let name = path.file_name().unwrap().to_str().unwrap().to_string();
                walk(&path, format!("{prefix}{name}::"), out);
            }
        }
    }
    let mut out = Vec::new();
    walk(src, "crate::".to_string(), &mut out);
    out
}

#[test]
fn no_crate_has_modules_that_import_themselves_through_others() {
    let crates = crates();
    assert!(crates.len() >= 16, "{crates:?}");
    let mut checked = 0;
    let mut graphs = BTreeMap::new();
    let mut circles = Vec::new();
    for src in &crates {
        assert!(src.is_dir(), "{} is no folder", src.display());
        let reexports = reexports(src);
        for (dir, prefix) in folders(src) {
            let graph = graph(&dir, &prefix, &reexports);
            for module in graph.keys() {
                if let Some(path) = cycle(&graph, module) {
                    circles.push(format!(
                        "{}: {}",
                        dir.strip_prefix(ROOT).unwrap_or(&dir).display(),
                        path.join(" -> ")
                    ));
                }
            }
            checked += graph.len();
            let key = dir.strip_prefix(ROOT).unwrap_or(&dir).display().to_string();
            graphs.insert(key, graph);
        }
    }
    assert!(
        circles.is_empty(),
        "import circles:\n{}",
        circles.join("\n")
    );
    assert!(checked > 100, "modules were found: {checked}");
    // hal's parts, bottom up: transports, the plugin contract, recording,
    // profiles, running. A part imports only those below it.
    let hal = &graphs["hal/src"];
    let order = ["transport", "plugin", "record", "profile", "run"];
    for (i, part) in order.iter().enumerate() {
        let uses = hal
            .get(*part)
            .unwrap_or_else(|| panic!("hal has no part {part}: {hal:?}"));
        for used in uses {
            let below = order[..i].contains(&used.as_str());
            assert!(below, "hal's {part} imports {used}, not a part below it");
        }
    }
    // The contract's leaves import nothing of the crate's but each other.
    let plugin = &graphs["hal/src/plugin"];
    assert!(plugin["params"].is_empty(), "{:?}", plugin["params"]);
}

#[test]
fn hal_embeds_no_profile_of_the_application() {
    // The shipped profiles are the application's (`src/builtin.rs`), given
    // to hal through the registry.
    let hal = all_code(&Path::new(ROOT).join("hal/src"));
    assert!(!hal.contains("profiles/"), "hal names the profiles/ folder");
    let builtin = std::fs::read_to_string(Path::new(ROOT).join("src/builtin.rs")).unwrap();
    assert!(
        builtin.contains("include_str!(\"../profiles/sim.toml\")"),
        "src/builtin.rs does not ship the sim profile"
    );
}

#[test]
fn library_code_returns_typed_errors() {
    // ARCHITECTURE.md, Errors: `Result<_, String>` is left only in the
    // command-line tool (`src/commands/`, `src/main.rs`), whose errors all
    // end as messages. Unit tests may use it.
    fn walk(path: &Path, out: &mut Vec<String>) {
        if path.is_dir() {
            if path.ends_with("src/commands") {
                return;
            }
            for entry in std::fs::read_dir(path).unwrap().flatten() {
                walk(&entry.path(), out);
            }
        } else if path.extension().is_some_and(|e| e == "rs") && !path.ends_with("src/main.rs") {
            for (i, line) in code_of(path).lines().enumerate() {
                let stringly = line
                    .find("Result<")
                    .is_some_and(|at| line[at..].contains(", String>"));
                if stringly {
                    let file = path.strip_prefix(ROOT).unwrap_or(path);
                    out.push(format!("{}:{}: {}", file.display(), i + 1, line.trim()));
                }
            }
        }
    }
    let mut found = Vec::new();
    for src in crates() {
        walk(&src, &mut found);
    }
    assert!(
        found.is_empty(),
        "Result<_, String> in library code:\n{}",
        found.join("\n")
    );
}

#[test]
fn hal_names_no_device_s_fault() {
    // An IMU's or a motor's faults are its plugin's, offered through the
    // contract (`Plugin::fault_offer`, `injectable_faults`): hal's code
    // names none of them.
    let hal = all_code(&Path::new(ROOT).join("hal/src"));
    let offers = exohal::builtin::registry().fault_offers();
    assert!(offers.len() >= 2, "the emulators offer faults: {offers:?}");
    for (_, plugin, offer) in offers {
        for fault in offer.faults {
            assert!(
                !hal.contains(&format!("\"{}\"", fault.name)),
                "hal names {plugin}'s fault {:?}",
                fault.name
            );
        }
    }
}

#[test]
fn hal_names_no_world_s_table() {
    // A world's profile tables are its plugin's, declared through the
    // contract (`WorldPlugin::tables`): hal's code names none of them, and
    // its own sections are none of them.
    let hal = all_code(&Path::new(ROOT).join("hal/src"));
    let worlds = exohal::builtin::registry();
    assert!(worlds.worlds().len() >= 2, "the sim and the replay worlds");
    for world in worlds.worlds() {
        for table in world.tables() {
            let quoted = format!("\"{}\"", table.name);
            assert!(
                !hal.contains(&quoted),
                "hal names {}'s table {quoted}",
                world.name()
            );
            assert!(!exohal_hal::profile::SECTIONS.contains(&table.name));
        }
    }
}

//! docs/design.md is what the code cites: every `docs/design.md §N` in the
//! sources names a section that exists, and every file and test its table of
//! the paper's equations names is there.

use std::path::{Path, PathBuf};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn design() -> String {
    std::fs::read_to_string(Path::new(ROOT).join("docs/design.md")).unwrap()
}

/// Every `.rs` file of the workspace but build output and vendored code.
fn sources() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).unwrap().flatten() {
            let path = entry.path();
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if path.is_dir() {
                if !matches!(name.as_ref(), "target" | "vendor" | ".git") {
                    walk(&path, out);
                }
            } else if name.ends_with(".rs") {
                out.push(path);
            }
        }
    }
    let mut out = Vec::new();
    walk(Path::new(ROOT), &mut out);
    out
}

#[test]
fn every_cited_section_of_the_design_exists() {
    let design = design();
    let sections: Vec<String> = design
        .lines()
        .filter_map(|l| l.strip_prefix("## "))
        .filter_map(|h| h.split_once('.').map(|(n, _)| n.to_string()))
        .collect();
    assert!(sections.len() >= 8, "{sections:?}");
    let mut cited = 0;
    for file in sources() {
        if file.ends_with("tests/docs.rs") {
            continue;
        }
        let text = std::fs::read_to_string(&file).unwrap();
        for (at, _) in text.match_indices("docs/design.md §") {
            let number: String = text[at + "docs/design.md §".len()..]
                .chars()
                .take_while(char::is_ascii_digit)
                .collect();
            assert!(
                sections.contains(&number),
                "{} cites docs/design.md §{number}, which has sections {sections:?}",
                file.display()
            );
            cited += 1;
        }
    }
    assert!(cited >= 5, "the sources cite the design {cited} times");
}

#[test]
fn the_equation_table_names_files_and_tests_that_exist() {
    let design = design();
    let rows: Vec<&str> = design
        .lines()
        .filter(|l| l.starts_with("| ") && l[2..].starts_with(|c: char| c.is_ascii_digit()))
        .collect();
    let numbers: Vec<u32> = rows
        .iter()
        .map(|r| r[2..].split(' ').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(numbers, (1..=12).collect::<Vec<_>>(), "Eqs. 1-12, in order");
    let all: Vec<(PathBuf, String)> = sources()
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            (p, text)
        })
        .collect();
    for row in rows {
        for (i, quoted) in row.split('`').enumerate() {
            if i % 2 == 0 {
                continue;
            }
            if quoted.contains('/') {
                assert!(
                    Path::new(ROOT).join(quoted).exists(),
                    "{quoted} (in {row:?}) does not exist"
                );
            } else if quoted.contains("::") {
                let (ty, method) = quoted.split_once("::").unwrap();
                assert!(
                    all.iter().any(|(_, t)| t.contains(&format!("impl {ty} "))
                        && t.contains(&format!("fn {method}("))),
                    "{quoted} (in {row:?}) is not a method anywhere"
                );
            } else if !quoted.ends_with(".rs") {
                let found = all.iter().any(|(_, t)| {
                    t.contains(&format!("fn {quoted}(")) || t.contains(&format!("fn {quoted}<"))
                });
                assert!(found, "no fn {quoted} (in {row:?})");
            }
        }
    }
}

/// The workspace's `rust-version` is README's "Rust X.Y", every crate
/// inherits it, and it is the highest any dependency declares: not lower
/// (a promise the build breaks) nor higher (a dependency held back for
/// nothing). Our own code is held to it by clippy's `incompatible_msrv`.
#[test]
fn one_rust_version_in_the_workspace_readme_and_dependencies() {
    let manifest = |path: &Path| -> String { std::fs::read_to_string(path).unwrap() };
    let workspace = manifest(&Path::new(ROOT).join("Cargo.toml"));
    let version = workspace
        .lines()
        .find_map(|l| l.strip_prefix("rust-version = "))
        .map(|v| v.trim().trim_matches('"').to_string())
        .expect("[workspace.package] rust-version");
    let readme = manifest(&Path::new(ROOT).join("README.md"));
    assert!(
        readme.contains(&format!("needs Rust {version} or later")),
        "README.md does not say Rust {version}"
    );
    let members = workspace
        .lines()
        .find_map(|l| l.strip_prefix("members = "))
        .expect("[workspace] members");
    let members: Vec<&str> = members
        .trim_matches(['[', ']'])
        .split(',')
        .map(|m| m.trim().trim_matches('"'))
        .collect();
    assert!(members.len() > 10, "{members:?}");
    for member in &members {
        let text = manifest(&Path::new(ROOT).join(member).join("Cargo.toml"));
        assert!(
            text.contains("rust-version.workspace = true"),
            "{member}/Cargo.toml does not inherit the workspace's rust-version"
        );
    }
    let out = std::process::Command::new(env!("CARGO"))
        .args(["metadata", "--format-version", "1", "--offline"])
        .current_dir(ROOT)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let metadata: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ours: Vec<&str> = metadata["workspace_members"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|m| m.as_str())
        .collect();
    let parse = |v: &str| -> Vec<u32> { v.split('.').map(|p| p.parse().unwrap_or(0)).collect() };
    let highest = metadata["packages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| !ours.contains(&p["id"].as_str().unwrap_or_default()))
        .filter_map(|p| Some((parse(p["rust_version"].as_str()?), p["name"].as_str()?)))
        .max()
        .unwrap();
    let mut ours_version = parse(&version);
    ours_version.resize(highest.0.len().max(ours_version.len()), 0);
    let mut theirs = highest.0.clone();
    theirs.resize(ours_version.len(), 0);
    assert_eq!(
        ours_version, theirs,
        "the workspace says Rust {version}; the highest a dependency needs is {:?} ({})",
        highest.0, highest.1
    );
}

/// GitHub's anchor for a heading: lower case, punctuation dropped, spaces
/// as hyphens.
fn anchor(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || matches!(c, ' ' | '-' | '_'))
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// README is the front page (at most 300 lines), and every relative link in
/// it and in the pages under `docs/` names a file that exists and, with a
/// `#fragment`, a heading of that file.
#[test]
fn readme_is_a_front_page_and_every_link_of_the_docs_resolves() {
    let root = Path::new(ROOT);
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let lines = readme.lines().count();
    assert!(
        lines <= 300,
        "README.md is {lines} lines: move a part to docs/"
    );
    let mut pages = vec![root.join("README.md"), root.join("ARCHITECTURE.md")];
    for entry in std::fs::read_dir(root.join("docs")).unwrap().flatten() {
        if entry.path().extension().is_some_and(|e| e == "md") {
            pages.push(entry.path());
        }
    }
    let headings = |path: &Path| -> Vec<String> {
        let text = std::fs::read_to_string(path).unwrap_or_default();
        let mut fenced = false;
        let mut out = Vec::new();
        for line in text.lines() {
            if line.starts_with("```") {
                fenced = !fenced;
            } else if !fenced && line.starts_with('#') {
                out.push(anchor(line.trim_start_matches('#')));
            }
        }
        out
    };
    let mut broken = Vec::new();
    let mut checked = 0;
    for page in &pages {
        let text = std::fs::read_to_string(page).unwrap();
        for (at, _) in text.match_indices("](") {
            let rest = &text[at + 2..];
            let Some(end) = rest.find(')') else { continue };
            let target = &rest[..end];
            if target.contains("://") || target.starts_with("mailto:") || target.contains(' ') {
                continue;
            }
            let (file, fragment) = target.split_once('#').unwrap_or((target, ""));
            let file = if file.is_empty() {
                page.clone()
            } else {
                page.parent().unwrap().join(file)
            };
            checked += 1;
            if !file.exists() {
                broken.push(format!("{}: {target}: no such file", page.display()));
            } else if !fragment.is_empty()
                && file.extension().is_some_and(|e| e == "md")
                && !headings(&file).iter().any(|h| h == fragment)
            {
                broken.push(format!("{}: {target}: no such heading", page.display()));
            }
        }
    }
    assert!(checked > 40, "only {checked} links found");
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}

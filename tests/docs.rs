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

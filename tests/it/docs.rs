//! The documents stay true: every path ARCHITECTURE.md (and the other documents that name files)
//! give in backticks exists inside the repository, and no file points to the developers' folder
//! beside it, which a clone does not have.

use crate::repo;
use std::path::{Path, PathBuf};

fn files_named(dir: &Path, name: &str, found: &mut usize) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        let n = e.file_name();
        if n == "target" || n == ".git" {
            continue;
        }
        if p.is_dir() {
            files_named(&p, name, found);
        } else if n == name {
            *found += 1;
        }
    }
}

/// Which backticked tokens with a `/` are read as repository paths.
#[derive(Clone, Copy, PartialEq)]
enum Rule {
    /// ARCHITECTURE.md is a map: every one.
    EverySlash,
    /// Other documents: one that ends with `/` or whose last part has an extension, and does not
    /// start with `/` (`/usr/bin/time`, a topic name); `can_msgs/msg/Frame` or
    /// `target/release/guidance` are not files of the repository.
    LooksLikeAFile,
}

fn looks_like_a_file(token: &str) -> bool {
    let last = token.rsplit('/').next().unwrap_or("");
    !token.starts_with('/') && (token.ends_with('/') || last.contains('.'))
}

/// The backticked paths of `doc` (a path in the repository): how many were checked, and those
/// that are not inside the repository.
fn check_paths(root: &Path, doc: &str, rule: Rule) -> (usize, Vec<String>) {
    let text = std::fs::read_to_string(root.join(doc)).unwrap();
    let mut missing = Vec::new();
    let mut checked = 0;
    for (k, token) in text.split('`').enumerate() {
        // Odd pieces are inside backticks.
        if k % 2 == 0 || token.contains(' ') || token.contains('\n') {
            continue;
        }
        let is_source = [".rs", ".toml", ".md", ".py", ".ttf"]
            .iter()
            .any(|e| token.ends_with(e));
        if token.contains('/') && !token.contains("::") {
            if rule == Rule::LooksLikeAFile && !looks_like_a_file(token) {
                continue;
            }
            // A repository path, from its root; a glob names its folder.
            let path = token.split('*').next().unwrap().trim_end_matches('/');
            if path.is_empty() {
                continue;
            }
            checked += 1;
            let inside = !path.starts_with('/') && !path.split('/').any(|c| c == "..");
            if !inside || !root.join(path).exists() {
                missing.push(token.to_string());
            }
        } else if is_source && !token.contains("::") {
            // A bare file name: some file of the repository has it.
            checked += 1;
            let mut found = 0;
            files_named(root, token, &mut found);
            if found == 0 {
                missing.push(token.to_string());
            }
        }
    }
    (checked, missing)
}

#[test]
fn every_path_in_the_architecture_map_exists() {
    let (checked, missing) = check_paths(&repo(), "ARCHITECTURE.md", Rule::EverySlash);
    assert!(
        checked > 50,
        "only {checked} paths found: is the map still written in backticks?"
    );
    assert!(
        missing.is_empty(),
        "ARCHITECTURE.md names paths that do not exist: {missing:?}"
    );
}

#[test]
fn every_path_in_the_other_documents_exists() {
    let root = repo();
    for doc in [
        "model/README.md",
        "benches/README.md",
        "ingest/tests/data/peers/README.md",
    ] {
        let (checked, missing) = check_paths(&root, doc, Rule::LooksLikeAFile);
        assert!(checked > 0, "no paths found in {doc}: still in backticks?");
        assert!(
            missing.is_empty(),
            "{doc} names paths that do not exist: {missing:?}"
        );
    }
}

fn walk(dir: &Path, files: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let n = e.file_name();
        if n == "target" || n == ".git" {
            continue;
        }
        let p = e.path();
        if p.is_dir() {
            walk(&p, files);
        } else {
            files.push(p);
        }
    }
}

/// Every file git tracks; without git (or outside a clone) every file of the tree but `target/`
/// and `.git`.
fn repository_files(root: &Path) -> Vec<PathBuf> {
    let listed = std::process::Command::new("git")
        .args(["ls-files", "-z"])
        .current_dir(root)
        .output();
    if let Ok(o) = listed {
        if o.status.success() && !o.stdout.is_empty() {
            return o
                .stdout
                .split(|b| *b == 0)
                .filter(|p| !p.is_empty())
                .map(|p| root.join(String::from_utf8_lossy(p).into_owned()))
                .collect();
        }
    }
    let mut files = Vec::new();
    walk(root, &mut files);
    files
}

#[test]
fn no_document_points_outside_the_repository() {
    // Built from pieces, so this file does not name them itself.
    let needles = [
        concat!("shared", "/seed"),
        concat!("shared", "/peers"),
        concat!("shared", "/DESIGN.md"),
        concat!("shared", "/STYLE.md"),
        concat!("..", "/shared"),
    ];
    let root = repo();
    let files = repository_files(&root);
    assert!(files.len() > 100, "only {} files found", files.len());
    let mut found = Vec::new();
    for f in &files {
        // A binary file, or one listed but not there, is not a document.
        let Ok(text) = std::fs::read_to_string(f) else {
            continue;
        };
        let rel = f.strip_prefix(&root).unwrap_or(f.as_path());
        for n in needles {
            if text.contains(n) {
                found.push(format!("{}: {n}", rel.display()));
            }
        }
    }
    assert!(
        found.is_empty(),
        "files point outside the repository (a clone does not have it): {found:?}"
    );
}

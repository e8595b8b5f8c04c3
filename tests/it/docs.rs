//! The map stays true: every path ARCHITECTURE.md names in backticks exists.

use crate::repo;
use std::path::Path;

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

#[test]
fn every_path_in_the_architecture_map_exists() {
    let root = repo();
    let text = std::fs::read_to_string(root.join("ARCHITECTURE.md")).unwrap();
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
            // A repository path (shared/ sits beside the repository); a glob names its folder.
            let path = token.split('*').next().unwrap().trim_end_matches('/');
            let (base, rel) = match path.strip_prefix("shared/") {
                Some(r) => (root.join("../shared"), r.to_string()),
                None if path == "shared" => (root.join(".."), "shared".into()),
                None => (root.clone(), path.to_string()),
            };
            if path.is_empty() {
                continue;
            }
            checked += 1;
            if !base.join(&rel).exists() {
                missing.push(token.to_string());
            }
        } else if is_source && !token.contains("::") {
            // A bare file name: some file of the repository has it.
            checked += 1;
            let mut found = 0;
            files_named(&root, token, &mut found);
            if found == 0 {
                missing.push(token.to_string());
            }
        }
    }
    assert!(
        checked > 50,
        "only {checked} paths found: is the map still written in backticks?"
    );
    assert!(
        missing.is_empty(),
        "ARCHITECTURE.md names paths that do not exist: {missing:?}"
    );
}

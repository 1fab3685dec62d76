//! The workspace's layout rules, checked on the sources themselves:
//!
//! - no two top-level learner modules import each other, directly or round a circle
//!   (`crate::run` may use `crate::scheduler`, never the other way round as well);
//! - every source file says what it is for in a `//!` module doc;
//! - no source file is over 500 lines unless its module doc says why;
//! - the learner asks the domain config its questions: no `DomainConfig::` variant
//!   is matched below `learner/src/`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const LIMIT: usize = 500;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                files.push(path);
            }
        }
    }
    files.sort();
    files
}

/// The top-level module a learner source file belongs to (`run/training.rs` ->
/// `run`), or `None` for lib.rs and main.rs.
fn top_module(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).unwrap();
    let first = rel.components().next()?.as_os_str().to_string_lossy();
    let name = first.trim_end_matches(".rs").to_string();
    (name != "lib" && name != "main").then_some(name)
}

/// The top-level modules `text` names as `crate::<module>` (in `use` lines and paths).
fn crate_references(text: &str) -> BTreeSet<String> {
    let mut refs = BTreeSet::new();
    for line in text.lines() {
        let code = line.split("//").next().unwrap_or("");
        let mut rest = code;
        while let Some(i) = rest.find("crate::") {
            rest = &rest[i + "crate::".len()..];
            if let Some(stripped) = rest.strip_prefix('{') {
                // `use crate::{a, b::c}`: every first segment in the braces.
                let inner = stripped.split('}').next().unwrap_or("");
                for part in inner.split(',') {
                    let name: String = part
                        .trim()
                        .chars()
                        .take_while(|c| c.is_alphanumeric() || *c == '_')
                        .collect();
                    if !name.is_empty() {
                        refs.insert(name);
                    }
                }
            } else {
                let name: String = rest
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() {
                    refs.insert(name);
                }
            }
        }
    }
    refs
}

#[test]
fn learner_modules_import_each_other_without_a_circle() {
    let src = workspace().join("learner/src");
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for file in rust_files(&src) {
        let Some(module) = top_module(&src, &file) else {
            continue;
        };
        let text = std::fs::read_to_string(&file).unwrap();
        let deps = graph.entry(module.clone()).or_default();
        deps.extend(crate_references(&text).into_iter().filter(|d| *d != module));
    }
    assert!(graph.contains_key("run") && graph["run"].contains("scheduler"));
    // Depth-first search for a back edge.
    fn visit(
        node: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(i) = path.iter().position(|p| p == node) {
            let mut circle = path[i..].to_vec();
            circle.push(node.to_string());
            return Some(circle);
        }
        if done.contains(node) {
            return None;
        }
        path.push(node.to_string());
        for dep in graph.get(node).into_iter().flatten() {
            if let Some(circle) = visit(dep, graph, path, done) {
                return Some(circle);
            }
        }
        path.pop();
        done.insert(node.to_string());
        None
    }
    let mut done = BTreeSet::new();
    for node in graph.keys() {
        if let Some(circle) = visit(node, &graph, &mut Vec::new(), &mut done) {
            panic!("learner modules import each other: {}", circle.join(" -> "));
        }
    }
}

#[test]
fn every_source_file_has_a_module_doc_and_a_reasonable_length() {
    let root = workspace();
    let dirs = [
        "common/src",
        "learner/src",
        "worker/src",
        "proto/src",
        "tests",
    ];
    let files: Vec<PathBuf> = dirs
        .iter()
        .flat_map(|d| rust_files(&root.join(d)))
        .collect();
    // Files pulled into another with `include!` (data tables) cannot have an inner doc.
    let mut included = BTreeSet::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        for rest in text.split("include!(\"").skip(1) {
            included.extend(rest.split('"').next().map(String::from));
        }
    }
    let mut problems = Vec::new();
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        let name = file.strip_prefix(&root).unwrap().display().to_string();
        let base = file.file_name().unwrap().to_string_lossy().into_owned();
        if !text.starts_with("//!") && !included.contains(&base) {
            problems.push(format!("{name}: no `//!` module doc at the top"));
        }
        let lines = text.lines().count();
        let doc: String = text
            .lines()
            .take_while(|l| l.starts_with("//!"))
            .collect::<Vec<_>>()
            .join("\n");
        if lines > LIMIT && !doc.contains("longer than 500 lines") {
            problems.push(format!(
                "{name}: {lines} lines, and its module doc does not say why it is longer than 500 lines"
            ));
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn the_learner_does_not_tell_domains_apart() {
    let src = workspace().join("learner/src");
    let offenders: Vec<String> = rust_files(&src)
        .into_iter()
        .filter(|f| {
            std::fs::read_to_string(f)
                .unwrap()
                .lines()
                .any(|l| l.contains("DomainConfig::") && !l.trim_start().starts_with("//"))
        })
        .map(|f| f.display().to_string())
        .collect();
    assert!(
        offenders.is_empty(),
        "domain knowledge in the learner (ask the domain config instead): {offenders:?}"
    );
}

#[test]
fn the_reference_parser_sees_braced_and_plain_imports() {
    let refs = crate_references(
        "use crate::{error::Result, stop::Stop};\nlet x = crate::plots::f(); // crate::hidden\n",
    );
    assert_eq!(
        refs.into_iter().collect::<Vec<_>>(),
        ["error", "plots", "stop"]
    );
}

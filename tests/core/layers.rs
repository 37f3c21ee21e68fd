//! The runtime's source layout, read from `src/` (docs/ARCHITECTURE.md, the layers): the files'
//! imports of each other (`crate::` and `super::` paths outside comments and `mod tests`) form
//! no circle, and `unsafe` code appears only in the FFI (`src/ffi/`) and the compact SIMD
//! kernels (`src/nets/compact.rs`).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const SRC: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/src");

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("src/ is readable") {
        let path = entry.expect("a directory entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// A file's module path: `src/ffi/job.rs` → `ffi::job`, `src/nets/mod.rs` → `nets`.
fn module_of(path: &Path) -> String {
    let rel = path.strip_prefix(SRC).unwrap().with_extension("");
    let mut parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if parts.last().is_some_and(|p| p == "mod") {
        parts.pop();
    }
    parts.join("::")
}

/// The code of a file without its comments and its `#[cfg(test)] mod tests` block (the last
/// item of a file by this codebase's convention).
fn code_of(text: &str) -> String {
    let text = match text.find("#[cfg(test)]\nmod tests") {
        Some(at) => &text[..at],
        None => text,
    };
    text.lines()
        .map(|line| match line.find("//") {
            Some(at) => &line[..at],
            None => line,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every path this code names from `prefix` (`crate::` or `super::`), with each `{a, b::c}`
/// group expanded: `crate::batch::{x, sealed::y}` → `batch::x`, `batch::sealed::y`.
fn paths_after(code: &str, prefix: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = code;
    while let Some(at) = rest.find(prefix) {
        let before = rest[..at].chars().last();
        rest = &rest[at + prefix.len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            continue; // e.g. `super::super::` or `my_crate::`
        }
        let head: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':')
            .collect();
        let head = head.trim_end_matches(':').to_string();
        let after = &rest[head.len()..].trim_start_matches(':');
        if after.starts_with('{') {
            let end = after.find('}').unwrap_or(after.len());
            for item in after[1..end].split(',') {
                let item = item.split(" as ").next().unwrap().trim();
                if !item.is_empty() {
                    out.push(
                        format!("{head}::{item}")
                            .trim_start_matches("::")
                            .to_string(),
                    );
                }
            }
        } else {
            out.push(head);
        }
    }
    out
}

/// The longest module of `modules` that `path` starts with.
fn resolve<'a>(path: &str, modules: &'a BTreeSet<String>) -> Option<&'a String> {
    let parts: Vec<&str> = path.split("::").collect();
    (1..=parts.len())
        .rev()
        .find_map(|k| modules.get(&parts[..k].join("::")))
}

#[test]
fn the_source_files_import_each_other_without_a_circle() {
    let mut files = Vec::new();
    rust_files(Path::new(SRC), &mut files);
    let modules: BTreeSet<String> = files.iter().map(|p| module_of(p)).collect();
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for path in &files {
        let module = module_of(path);
        if module == "lib" {
            continue;
        }
        let code = code_of(&std::fs::read_to_string(path).unwrap());
        let parent = module.rsplit_once("::").map(|(p, _)| p.to_string());
        let mut named = paths_after(&code, "crate::");
        if let Some(parent) = &parent {
            named.extend(
                paths_after(&code, "super::")
                    .into_iter()
                    .map(|p| format!("{parent}::{p}")),
            );
        }
        for p in named {
            if let Some(target) = resolve(&p, &modules) {
                // A module's own children and ancestors are its parts, not its imports.
                if *target != module && !module.starts_with(&format!("{target}::")) {
                    edges
                        .entry(module.clone())
                        .or_default()
                        .insert(target.clone());
                }
            }
        }
    }
    assert!(
        edges.get("batch").is_some_and(|e| e.contains("parts")),
        "the reader lost the edge batch -> parts: {edges:?}"
    );
    // Depth-first search for a back edge.
    fn visit(
        m: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(m.to_string(), 1);
        stack.push(m.to_string());
        for next in edges.get(m).into_iter().flatten() {
            match state.get(next.as_str()) {
                Some(1) => {
                    let from = stack.iter().position(|s| s == next).unwrap();
                    let mut circle = stack[from..].to_vec();
                    circle.push(next.clone());
                    return Some(circle);
                }
                Some(_) => {}
                None => {
                    if let Some(c) = visit(next, edges, state, stack) {
                        return Some(c);
                    }
                }
            }
        }
        stack.pop();
        state.insert(m.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for m in &modules {
        if !state.contains_key(m.as_str()) {
            if let Some(circle) = visit(m, &edges, &mut state, &mut Vec::new()) {
                panic!(
                    "the source files import each other in a circle: {}",
                    circle.join(" -> ")
                );
            }
        }
    }
}

#[test]
fn unsafe_code_is_only_in_the_ffi_and_the_compact_kernels() {
    let mut files = Vec::new();
    rust_files(Path::new(SRC), &mut files);
    let mut found = Vec::new();
    for path in &files {
        let module = module_of(path);
        if module == "ffi" || module.starts_with("ffi::") || module == "nets::compact" {
            continue;
        }
        let code = code_of(&std::fs::read_to_string(path).unwrap());
        let words = code.split(|c: char| !(c.is_alphanumeric() || c == '_'));
        if words.into_iter().any(|w| w == "unsafe") {
            found.push(module);
        }
    }
    assert!(
        found.is_empty(),
        "unsafe outside src/ffi/ and src/nets/compact.rs: {found:?}"
    );
}

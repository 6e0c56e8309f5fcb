//! The module graph respects the layering of DESIGN.md §2 and `src/lib.rs` (issue #11): every
//! `crate::<module>` path in a top-level module's code (comments aside) names a module of a strictly lower
//! layer, so there is neither an upward nor a circular import between top-level modules.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Layer of each top-level module, lowest first (the table in `src/lib.rs`). A module may
/// import only from strictly lower layers.
const LAYERS: &[(&str, u32)] = &[
    ("geometry", 0),
    ("hash", 0),
    ("onnx", 0),
    ("parts", 1),
    ("render", 1),
    ("vision", 1),
    ("mixture", 1),
    ("registration", 1),
    ("results", 1),
    ("linemod", 2),
    ("eval", 2),
    ("bop", 3),
    ("mopr", 3),
    ("metric", 3),
    ("segment", 3),
    ("picking", 3),
    ("sim", 4),
    ("camera", 5),
    ("store", 6),
    ("config", 7),
    ("server", 8),
    ("experiments", 8),
];

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// `crate::name` occurrences in `text` (identifiers after `crate::`).
fn crate_paths(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut rest = text;
    while let Some(i) = rest.find("crate::") {
        let after = &rest[i + "crate::".len()..];
        let name: String = after
            .chars()
            .take_while(|c| c.is_ascii_lowercase() || *c == '_' || c.is_ascii_digit())
            .collect();
        if !name.is_empty() {
            out.insert(name);
        }
        rest = after;
    }
    out
}

#[test]
fn no_upward_or_circular_imports() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let layer: BTreeMap<&str, u32> = LAYERS.iter().copied().collect();
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut violations = Vec::new();
    let mut seen_modules = BTreeSet::new();
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        let top = rel.components().next().unwrap().as_os_str().to_string_lossy().to_string();
        let top = top.trim_end_matches(".rs").to_string();
        if matches!(top.as_str(), "lib" | "main" | "bin" | "cli") {
            continue;
        }
        let Some(&mine) = layer.get(top.as_str()) else {
            violations.push(format!("{}: module `{top}` has no layer in LAYERS", rel.display()));
            continue;
        };
        seen_modules.insert(top.clone());
        // Comments (doc links to higher layers are not imports) are skipped.
        let text: String = std::fs::read_to_string(f)
            .unwrap()
            .lines()
            .filter(|l| !l.trim_start().starts_with("//"))
            .collect::<Vec<_>>()
            .join("\n");
        for dep in crate_paths(&text) {
            if dep == top {
                continue;
            }
            match layer.get(dep.as_str()) {
                Some(&theirs) if theirs < mine => {}
                Some(&theirs) => violations.push(format!(
                    "{}: `{top}` (layer {mine}) imports `crate::{dep}` (layer {theirs})",
                    rel.display()
                )),
                // Macros and items at the crate root (e.g. `crate::some_macro`) are not modules.
                None => {}
            }
        }
    }
    assert!(violations.is_empty(), "layering violations:\n{}", violations.join("\n"));
    assert!(seen_modules.len() >= 10, "found only {seen_modules:?}");
}

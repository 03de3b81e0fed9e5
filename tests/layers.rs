//! The library's modules depend one way (ARCHITECTURE.md): every
//! `crate::<module>` a module uses outside its tests must rank below it.
//! A known exception names its file and why; an exception no longer needed
//! fails too, so the list can only shrink.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

use std::collections::BTreeSet;
use std::path::Path;

/// Rank of each top-level module: lower is more basic. Same-rank modules
/// may not import each other.
const RANKS: &[(&str, u8)] = &[
    // The pure core: numbers in, numbers out.
    ("model", 0),
    ("record", 0),
    ("analysis", 1),
    ("csvout", 1),
    ("rig", 2),
    ("can", 3),
    ("rt", 4),
    // Configuration parses into the types above; batch runs the model offline.
    ("config", 5),
    ("batch", 5),
    // Adapters: transports, recorders, file formats, rendering.
    ("io", 6),
    ("report", 6),
    // Recordings as timed events, read through io's bounded MCAP reader.
    ("replay", 7),
    // The fuzz targets' bodies: any parser of the ranks below.
    ("fuzzing", 8),
    // The session wires adapters (its lifecycle: open, start, run, stop).
    ("session", 8),
];

/// Upward imports still in the code: (file under src/, module it imports, why).
const EXCEPTIONS: &[(&str, &str, &str)] = &[];

fn rank(m: &str) -> Option<u8> {
    RANKS.iter().find(|(n, _)| *n == m).map(|(_, r)| *r)
}

/// The top-level modules `text` names as `crate::<m>` (in paths and in
/// `use crate::{a::…, b}` groups), outside its `#[cfg(test)]` part.
fn imports(text: &str) -> BTreeSet<String> {
    let code = text.split("#[cfg(test)]").next().unwrap_or("");
    let mut out = BTreeSet::new();
    let mut rest = code;
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let body = &group[..group.find("};").unwrap_or(group.len())];
            let mut depth = 0;
            let mut start = 0;
            for (k, c) in body.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        push_head(&body[start..k], &mut out);
                        start = k + 1;
                    }
                    _ => {}
                }
            }
            push_head(&body[start..], &mut out);
        } else {
            push_head(rest, &mut out);
        }
    }
    out
}

fn push_head(path: &str, out: &mut BTreeSet<String>) {
    let head: String = path.trim_start().chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
    if !head.is_empty() && head != "self" {
        out.insert(head);
    }
}

fn files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn modules_depend_only_on_lower_layers() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut all = Vec::new();
    files(&src, &mut all);
    let mut violations = Vec::new();
    let mut used = BTreeSet::new();
    for path in all {
        let rel = path.strip_prefix(&src).unwrap().to_string_lossy().replace('\\', "/");
        let module = rel.split('/').next().unwrap().trim_end_matches(".rs").to_string();
        if matches!(module.as_str(), "cli" | "main" | "lib") {
            continue; // the binary and the crate root sit above everything
        }
        let own = rank(&module).unwrap_or_else(|| panic!("src/{rel}: module `{module}` has no rank in RANKS"));
        for m in imports(&std::fs::read_to_string(&path).unwrap()) {
            if m == module {
                continue;
            }
            let Some(r) = rank(&m) else { panic!("src/{rel}: imports `crate::{m}`, which has no rank") };
            if r < own {
                continue;
            }
            if let Some(e) = EXCEPTIONS.iter().find(|(f, to, _)| *f == rel && *to == m) {
                used.insert((e.0, e.1));
                continue;
            }
            violations.push(format!("src/{rel} ({module}, rank {own}) imports crate::{m} (rank {r})"));
        }
    }
    assert!(violations.is_empty(), "imports against the layering:\n  {}", violations.join("\n  "));
    for (f, to, why) in EXCEPTIONS {
        assert!(used.contains(&(*f, *to)), "exception src/{f} -> {to} is no longer needed ({why}): remove it");
    }
}

#[test]
fn the_import_scanner_reads_paths_and_groups_but_not_tests() {
    let text = "use crate::model::X;\nuse crate::{analysis::psd, can::{Frame, dbc}, record};\nfn f() { crate::rt::now(); }\n\
                #[cfg(test)]\nmod tests { use crate::io::bus; }";
    let got: Vec<String> = imports(text).into_iter().collect();
    assert_eq!(got, ["analysis", "can", "model", "record", "rt"]);
}

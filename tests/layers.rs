//! The module maps are what the code does (issue 15 item 3): every `crate::` path a module's code
//! names (its `use` lines and paths written out in full; comments and `#[cfg(test)]` code left
//! out) goes to a module its row of the map lists under "depends on", every listed module is
//! used, and the listed graph has no circle. Two maps: the README's table "Crates and modules"
//! for `brickseg`, `uvc/src/lib.rs`'s for `uvc` (whose rows for `transport::rusb` and the like
//! count for the top module). For `brickseg` the same holds for paths into the `uvc` crate.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

type Graph = BTreeMap<String, BTreeSet<String>>;

/// A map's rows: module -> the names in its "depends on" cell (parenthesised remarks and `-`
/// left out), from markdown table lines (after `prefix` is stripped from each line).
fn parse_map(text: &str, prefix: &str, skip: impl Fn(&str) -> bool) -> Graph {
    let mut map = Graph::new();
    for line in text.lines() {
        let Some(row) = line.strip_prefix(prefix) else { continue };
        let cells: Vec<&str> = row.trim().trim_matches('|').split('|').map(str::trim).collect();
        if cells.len() != 3 || !cells[0].starts_with('`') || skip(cells[0]) {
            continue;
        }
        let name = cells[0].trim_matches('`');
        let top = name.split("::").next().unwrap().to_string();
        let mut cell = cells[2].to_string();
        while let (Some(a), Some(b)) = (cell.find('('), cell.find(')')) {
            if b < a {
                break;
            }
            cell.replace_range(a..=b, "");
        }
        let deps = map.entry(top.clone()).or_default();
        for d in cell.split(',').map(|d| d.trim().trim_matches('`')) {
            if !d.is_empty() && d != "-" {
                deps.insert(d.split("::").next().unwrap().to_string());
            }
        }
        deps.remove(&top);
    }
    map
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The code of a file: comment lines and everything from the first `#[cfg(test)]` on left out;
/// a file named `tests.rs` is test code whole.
fn code_of(path: &Path) -> String {
    if path.file_name().is_some_and(|n| n == "tests.rs") {
        return String::new();
    }
    let text = std::fs::read_to_string(path).unwrap();
    let text = text.split("#[cfg(test)]").next().unwrap();
    text.lines().filter(|l| !l.trim_start().starts_with("//")).collect::<Vec<_>>().join("\n")
}

/// The identifiers that follow each `marker` (e.g. `crate::`) in `code`.
fn names_after<'a>(code: &'a str, marker: &str) -> Vec<&'a str> {
    let mut out = Vec::new();
    let mut rest = code;
    while let Some(i) = rest.find(marker) {
        let before = rest[..i].chars().next_back();
        rest = &rest[i + marker.len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            continue;
        }
        let end = rest.find(|c: char| !(c.is_alphanumeric() || c == '_')).unwrap_or(rest.len());
        out.push(&rest[..end]);
    }
    out
}

/// `lib.rs`'s `pub use module::{a, b}` lines: which module a name at the crate root comes from.
fn root_reexports(lib: &str) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    for line in lib.lines() {
        let Some(rest) = line.trim().strip_prefix("pub use ") else { continue };
        let Some((module, names)) = rest.trim_end_matches(';').split_once("::") else { continue };
        for n in names.trim_matches(|c| c == '{' || c == '}').split(',') {
            out.insert(n.trim().to_string(), module.to_string());
        }
    }
    out
}

/// What the code of `src` does: top module -> modules (and, with `crate_names`, crates) it names,
/// each with one file that names it.
fn actual(
    src: &Path,
    modules: &BTreeSet<String>,
    crate_names: &[&str],
) -> BTreeMap<String, BTreeMap<String, PathBuf>> {
    let reexports = root_reexports(&std::fs::read_to_string(src.join("lib.rs")).unwrap());
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let mut out: BTreeMap<String, BTreeMap<String, PathBuf>> = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(src).unwrap();
        let top = rel.iter().next().unwrap().to_string_lossy().trim_end_matches(".rs").to_string();
        if !modules.contains(&top) {
            continue;
        }
        let code = code_of(&f);
        let deps = out.entry(top.clone()).or_default();
        for n in names_after(&code, "crate::") {
            let module = reexports.get(n).cloned().unwrap_or_else(|| n.to_string());
            if module != top && modules.contains(&module) {
                deps.entry(module).or_insert_with(|| rel.to_path_buf());
            }
        }
        for c in crate_names {
            if !names_after(&code, &format!("{c}::")).is_empty() {
                deps.entry(c.to_string()).or_insert_with(|| rel.to_path_buf());
            }
        }
    }
    out
}

/// Every module in the map that `module` reaches; a circle shows as reaching itself.
fn reaches(map: &Graph, module: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut todo: Vec<&str> =
        map.get(module).map(|d| d.iter().map(String::as_str).collect()).unwrap_or_default();
    while let Some(m) = todo.pop() {
        if seen.insert(m.to_string()) {
            todo.extend(map.get(m).into_iter().flatten().map(String::as_str));
        }
    }
    seen
}

/// The problems of one crate's map against its code.
fn check(map_name: &str, map: &Graph, src: &Path, crate_names: &[&str]) -> Vec<String> {
    let modules: BTreeSet<String> = map.keys().cloned().collect();
    let code = actual(src, &modules, crate_names);
    let mut problems = Vec::new();
    for (module, listed) in map {
        let used = code.get(module).cloned().unwrap_or_default();
        for (dep, file) in &used {
            if !listed.contains(dep) {
                problems.push(format!(
                    "{module} uses {dep} ({}), which {map_name} does not list",
                    src.join(file).display()
                ));
            }
        }
        for dep in listed {
            if (modules.contains(dep) || crate_names.contains(&dep.as_str())) && !used.contains_key(dep) {
                problems.push(format!("{map_name} lists {dep} for {module}, which does not use it"));
            } else if !modules.contains(dep) && !crate_names.contains(&dep.as_str()) {
                problems
                    .push(format!("{map_name}: {module} depends on {dep}, which is no module of the map"));
            }
        }
        if reaches(map, module).contains(module) {
            problems.push(format!("{map_name}: {module} depends on itself through a circle"));
        }
    }
    // Every module of the crate has a row.
    for e in std::fs::read_dir(src).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().trim_end_matches(".rs").to_string();
        if !["lib", "main", "cli"].contains(&name.as_str()) && !name.contains('.') && !modules.contains(&name)
        {
            problems.push(format!("{map_name} has no row for module {name}"));
        }
    }
    problems
}

#[test]
fn the_readme_map_is_what_the_brickseg_modules_use() {
    let readme = std::fs::read_to_string(format!("{ROOT}/README.md")).unwrap();
    let section = readme.split("## Crates and modules").nth(1).expect("a section \"Crates and modules\"");
    let section = section.split("\n## ").next().unwrap();
    let map = parse_map(section, "", |first| first.contains("(crate") || first.contains("(binary"));
    assert!(map.len() >= 10, "{map:?}");
    let problems = check("the README's module map", &map, &Path::new(ROOT).join("src"), &["uvc"]);
    assert!(problems.is_empty(), "\n{}", problems.join("\n"));
}

#[test]
fn the_uvc_map_is_what_the_uvc_modules_use() {
    let lib = std::fs::read_to_string(format!("{ROOT}/uvc/src/lib.rs")).unwrap();
    let map = parse_map(&lib, "//! ", |_| false);
    assert!(map.len() >= 10, "{map:?}");
    let problems = check("uvc/src/lib.rs's module map", &map, &Path::new(ROOT).join("uvc/src"), &[]);
    assert!(problems.is_empty(), "\n{}", problems.join("\n"));
}

#[test]
fn the_checker_sees_an_unlisted_use_a_stale_entry_and_a_circle() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    std::fs::write(src.join("lib.rs"), "pub mod a;\npub mod b;\npub use b::Thing;\n").unwrap();
    // `a` uses `b` through a root re-export, and only in code (comments and tests don't count).
    std::fs::write(
        src.join("a.rs"),
        "// crate::c is a comment\nuse crate::Thing;\n#[cfg(test)]\nuse crate::c;\n",
    )
    .unwrap();
    std::fs::write(src.join("b.rs"), "pub struct Thing;\nfn f() { crate::a::g() }\n").unwrap();
    let map = parse_map("| `a` | x | - |\n| `b` | y | a, c (remark) |\n| `c` | z | b |\n", "", |_| false);
    std::fs::write(src.join("c.rs"), "").unwrap();
    let problems = check("map", &map, src, &[]);
    let text = problems.join("\n");
    assert!(text.contains("a uses b (") && text.contains("which map does not list"), "{text}");
    assert!(text.contains("map lists c for b, which does not use it"), "{text}");
    assert!(text.contains("b depends on itself through a circle"), "{text}");
    assert!(!text.contains("a uses c"), "comments and test code are not dependencies: {text}");
}

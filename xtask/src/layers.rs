//! `cargo xtask layers [WORKSPACE]`: checks that no module imports a module that
//! imports it back. For every crate root (`lib.rs`, `main.rs`) of the
//! workspace it reads the module tree from the `mod` declarations and the
//! `crate::`, `super::` and `self::` paths of each file (grouped `use`
//! imports included), and reduces every reference to one between two
//! sibling modules (the children of their nearest common ancestor that
//! hold them); a parent and its own descendants may refer to each other.
//! A cycle among siblings is an error naming its modules.

use anyhow::{Context, Result, bail};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A module path inside one crate (`[]` is the crate root).
type ModPath = Vec<String>;

/// One crate root's module tree: module path -> the file it is in.
struct Tree {
    root: PathBuf,
    files: BTreeMap<ModPath, PathBuf>,
}

/// The source without comments and string or char literals (so that paths
/// in docs and messages do not count).
fn strip(src: &str) -> String {
    let b: Vec<char> = src.chars().collect();
    let mut out = String::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        let next = b.get(i + 1).copied();
        if c == '/' && next == Some('/') {
            while i < b.len() && b[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && next == Some('*') {
            i += 2;
            while i + 1 < b.len() && !(b[i] == '*' && b[i + 1] == '/') {
                i += 1;
            }
            i += 2;
        } else if c == '"' {
            i += 1;
            while i < b.len() && b[i] != '"' {
                if b[i] == '\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
            out.push_str("\"\"");
        } else if c == 'r' && (next == Some('#') || next == Some('"')) && !ident_char(prev(&b, i)) {
            let mut j = i + 1;
            let mut hashes = 0;
            while j < b.len() && b[j] == '#' {
                hashes += 1;
                j += 1;
            }
            if j < b.len() && b[j] == '"' {
                let end: String = std::iter::once('"')
                    .chain((0..hashes).map(|_| '#'))
                    .collect();
                let rest: String = b[j + 1..].iter().collect();
                let skip = rest.find(&end).map_or(rest.chars().count(), |k| {
                    rest[..k].chars().count() + end.chars().count()
                });
                i = j + 1 + skip;
                out.push_str("\"\"");
            } else {
                out.push(c);
                i += 1;
            }
        } else if c == '\'' && i + 2 < b.len() && (b[i + 2] == '\'' || b[i + 1] == '\\') {
            // A char literal ('a', '\n', '\''); lifetimes have no closing quote.
            i += 1;
            while i < b.len() && b[i] != '\'' {
                if b[i] == '\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

fn prev(b: &[char], i: usize) -> char {
    if i == 0 { ' ' } else { b[i - 1] }
}

fn ident_char(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// The `mod NAME;` declarations of a stripped file.
fn declared_mods(src: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in src.lines() {
        let t = line.trim();
        let t = t.strip_prefix("pub(crate) ").unwrap_or(t);
        let t = t.strip_prefix("pub ").unwrap_or(t);
        if let Some(rest) = t.strip_prefix("mod ")
            && let Some(name) = rest.strip_suffix(';')
        {
            out.push(name.trim().to_string());
        }
    }
    out
}

impl Tree {
    /// The tree of the crate root `root` (a `lib.rs` or `main.rs`).
    fn read(root: &Path) -> Result<Tree> {
        let mut files = BTreeMap::new();
        let mut todo = vec![(Vec::new(), root.to_path_buf())];
        while let Some((path, file)) = todo.pop() {
            let src = std::fs::read_to_string(&file)
                .with_context(|| format!("reading {}", file.display()))?;
            let dir = match file.file_name().and_then(|n| n.to_str()) {
                Some("lib.rs" | "main.rs" | "mod.rs") => file.parent().unwrap().to_path_buf(),
                _ => file.with_extension(""),
            };
            for m in declared_mods(&strip(&src)) {
                let a = dir.join(format!("{m}.rs"));
                let b = dir.join(&m).join("mod.rs");
                let child = if a.is_file() {
                    a
                } else if b.is_file() {
                    b
                } else {
                    bail!("{}: `mod {m};` has no file", file.display());
                };
                let mut p = path.clone();
                p.push(m);
                todo.push((p, child));
            }
            files.insert(path, file);
        }
        Ok(Tree {
            root: root.to_path_buf(),
            files,
        })
    }

    /// The longest prefix of `path` that is a module of the tree.
    fn module_of(&self, path: &[String]) -> ModPath {
        (0..=path.len())
            .rev()
            .map(|n| path[..n].to_vec())
            .find(|p| self.files.contains_key(p))
            .unwrap_or_default()
    }
}

/// Every path a stripped file names from `crate`, `super` or `self`,
/// resolved against the file's module `here`, grouped imports expanded.
fn references(src: &str, here: &[String]) -> Vec<ModPath> {
    let chars: Vec<char> = src.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        if ident_char(prev(&chars, i)) || (i >= 2 && chars[i - 1] == ':' && chars[i - 2] == ':') {
            i += 1;
            continue;
        }
        let rest: String = chars[i..chars.len().min(i + 8)].iter().collect();
        let start = if rest.starts_with("crate::") {
            Some((Vec::new(), i + 7))
        } else if rest.starts_with("super::") || rest.starts_with("self::") {
            let mut base = here.to_vec();
            let mut j = i;
            loop {
                let r: String = chars[j..chars.len().min(j + 7)].iter().collect();
                if r.starts_with("super::") {
                    base.pop();
                    j += 7;
                } else if r.starts_with("self::") {
                    j += 6;
                } else {
                    break;
                }
            }
            Some((base, j))
        } else {
            None
        };
        match start {
            Some((base, j)) => {
                let end = expand(&chars, j, base, &mut out);
                i = end.max(i + 1);
            }
            None => i += 1,
        }
    }
    out
}

/// Reads a path (or a `{...}` group) at `chars[i..]` under `base`, pushing
/// each full path; returns where it ends.
fn expand(chars: &[char], mut i: usize, mut base: ModPath, out: &mut Vec<ModPath>) -> usize {
    loop {
        while i < chars.len() && chars[i].is_whitespace() {
            i += 1;
        }
        if i < chars.len() && chars[i] == '{' {
            i += 1;
            loop {
                while i < chars.len() && (chars[i].is_whitespace() || chars[i] == ',') {
                    i += 1;
                }
                if i >= chars.len() || chars[i] == '}' {
                    return i + 1;
                }
                let before = i;
                i = expand(chars, i, base.clone(), out);
                if i == before {
                    i += 1;
                }
            }
        }
        let s = i;
        while i < chars.len() && ident_char(chars[i]) {
            i += 1;
        }
        if s == i {
            out.push(base);
            return i;
        }
        let name: String = chars[s..i].iter().collect();
        if name != "self" {
            base.push(name);
        }
        if i + 1 < chars.len() && chars[i] == ':' && chars[i + 1] == ':' {
            i += 2;
        } else {
            out.push(base);
            return i;
        }
    }
}

/// The sibling edges of a tree: (parent, from child, to child).
fn sibling_edges(tree: &Tree) -> Result<BTreeSet<(ModPath, String, String)>> {
    let mut edges = BTreeSet::new();
    for (here, file) in &tree.files {
        let src = strip(&std::fs::read_to_string(file)?);
        for r in references(&src, here) {
            let target = tree.module_of(&r);
            let common = here.iter().zip(&target).take_while(|(a, b)| a == b).count();
            if common == here.len() || common == target.len() {
                continue;
            }
            edges.insert((
                here[..common].to_vec(),
                here[common].clone(),
                target[common].clone(),
            ));
        }
    }
    Ok(edges)
}

/// The cycles among the siblings of each parent, as module names.
fn cycles(edges: &BTreeSet<(ModPath, String, String)>) -> Vec<Vec<String>> {
    let mut by_parent: BTreeMap<&ModPath, BTreeMap<&str, Vec<&str>>> = BTreeMap::new();
    for (p, a, b) in edges {
        by_parent
            .entry(p)
            .or_default()
            .entry(a.as_str())
            .or_default()
            .push(b.as_str());
    }
    let mut found = Vec::new();
    for (parent, graph) in by_parent {
        let prefix = if parent.is_empty() {
            String::new()
        } else {
            format!("{}::", parent.join("::"))
        };
        let mut seen = BTreeSet::new();
        for &start in graph.keys() {
            // A path back to `start` from one of its edges.
            let mut stack: Vec<(&str, Vec<&str>)> = vec![(start, vec![start])];
            let mut visited = BTreeSet::new();
            while let Some((node, path)) = stack.pop() {
                for &next in graph.get(node).into_iter().flatten() {
                    if next == start {
                        let mut key = path.clone();
                        key.sort();
                        if seen.insert(key) {
                            found.push(path.iter().map(|m| format!("{prefix}{m}")).collect());
                        }
                    } else if visited.insert(next) {
                        let mut p = path.clone();
                        p.push(next);
                        stack.push((next, p));
                    }
                }
            }
        }
    }
    found
}

/// The crate roots of the workspace.
fn crate_roots(root: &Path) -> Vec<PathBuf> {
    let mut dirs = vec![root.join("src"), root.join("xtask/src")];
    if let Ok(entries) = std::fs::read_dir(root.join("crates")) {
        let mut more: Vec<PathBuf> = entries.flatten().map(|e| e.path().join("src")).collect();
        more.sort();
        dirs.extend(more);
    }
    dirs.iter()
        .flat_map(|d| [d.join("lib.rs"), d.join("main.rs")])
        .filter(|f| f.is_file())
        .collect()
}

/// Checks every crate root of the workspace at `args[0]` (default: this
/// one); prints how many sibling imports it checked.
pub fn run(args: &[String]) -> Result<()> {
    let root = args
        .first()
        .map(PathBuf::from)
        .unwrap_or_else(crate::setup::root);
    let mut problems = Vec::new();
    let mut checked = 0;
    for file in crate_roots(&root) {
        let tree = Tree::read(&file)?;
        let edges = sibling_edges(&tree)?;
        checked += edges.len();
        for c in cycles(&edges) {
            problems.push(format!(
                "{}: {} -> {}",
                tree.root
                    .strip_prefix(&root)
                    .unwrap_or(&tree.root)
                    .display(),
                c.join(" -> "),
                c[0]
            ));
        }
    }
    if !problems.is_empty() {
        bail!(
            "modules that import a module that imports them back:\n  {}",
            problems.join("\n  ")
        );
    }
    eprintln!("xtask: layers: {checked} sibling-module imports, no cycle");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(paths: Vec<ModPath>) -> Vec<String> {
        paths.into_iter().map(|p| p.join("::")).collect()
    }

    #[test]
    fn paths_and_groups_resolve() {
        let src = strip(
            "use crate::{a::{b, c::D}, e};\nuse super::f::G;\n// crate::comment\n\
             let s = \"crate::string\"; self::h::i();",
        );
        let here = vec!["x".to_string(), "y".to_string()];
        assert_eq!(
            names(references(&src, &here)),
            ["a::b", "a::c::D", "e", "x::f::G", "x::y::h::i"]
        );
    }

    #[test]
    fn a_cycle_between_siblings_is_found_and_a_parent_child_pair_is_not() {
        let e = |p: &[&str], a: &str, b: &str| {
            (
                p.iter().map(|s| s.to_string()).collect::<ModPath>(),
                a.to_string(),
                b.to_string(),
            )
        };
        let edges: BTreeSet<_> = [e(&[], "a", "b"), e(&[], "b", "c"), e(&["a"], "x", "y")]
            .into_iter()
            .collect();
        assert!(cycles(&edges).is_empty());
        let mut with_cycle = edges.clone();
        with_cycle.insert(e(&[], "c", "a"));
        assert_eq!(cycles(&with_cycle), vec![vec!["a", "b", "c"]]);
    }
}

//! The core's import order: every `use crate::…`, `super::…` and inline `crate::x::` path in
//! `src/` (tests included) must point at the file's own top-level module or one on a lower layer
//! of the order `src/lib.rs` states in its doc, and no two files may import each other, directly
//! or round a longer circle. The order is read from lib.rs, so the doc and this check cannot
//! drift. The scanner (`common/source.rs`) is a plain token scanner, not a Rust parser.

mod common;

use common::source::{rust_files, tokens, Token};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// One path a file names: where (line, the inline module it is written in) and the segments.
#[derive(Debug, Clone)]
struct Reference {
    line: usize,
    context: Vec<String>,
    segments: Vec<String>,
    /// `pub use` (a re-export): transparent for the circle check when it names a child.
    public_use: bool,
    /// The name a `use` brings into scope (the last segment or its `as` alias).
    binds: Option<String>,
    /// Written in `#[cfg(test)]` code (set once every file is read).
    test: bool,
}

struct SourceFile {
    path: PathBuf,
    module: Vec<String>,
    references: Vec<Reference>,
    inline_modules: Vec<Vec<String>>,
    /// Modules declared under `#[cfg(test)]` here (inline or `mod x;`), as absolute paths.
    test_modules: Vec<Vec<String>>,
}

fn module_of(src_dir: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src_dir).unwrap().with_extension("");
    let mut parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    if matches!(parts.last().map(String::as_str), Some("mod" | "lib")) {
        parts.pop();
    }
    parts
}

/// Expands a `use` tree starting at `toks[*i]` into (segments, bound name) pairs.
fn use_tree(toks: &[(Token, usize)], i: &mut usize, prefix: &[String], out: &mut Vec<(Vec<String>, Option<String>)>) {
    let mut path = prefix.to_vec();
    loop {
        match toks.get(*i).map(|t| &t.0) {
            Some(Token::Ident(name)) if name == "as" => {
                *i += 1;
                if let Some((Token::Ident(alias), _)) = toks.get(*i) {
                    let bound = (alias != "_").then(|| alias.clone());
                    out.push((std::mem::take(&mut path), bound));
                    *i += 1;
                }
                return;
            }
            Some(Token::Ident(name)) => {
                path.push(name.clone());
                *i += 1;
            }
            Some(Token::PathSep) => *i += 1,
            Some(Token::Star) => {
                *i += 1;
                out.push((std::mem::take(&mut path), None));
                return;
            }
            Some(Token::Open) => {
                *i += 1;
                loop {
                    use_tree(toks, i, &path, out);
                    match toks.get(*i).map(|t| &t.0) {
                        Some(Token::Comma) => *i += 1,
                        Some(Token::Close) => {
                            *i += 1;
                            return;
                        }
                        _ => return,
                    }
                    if toks.get(*i).map(|t| &t.0) == Some(&Token::Close) {
                        *i += 1;
                        return;
                    }
                }
            }
            _ => {
                if path.len() > prefix.len() {
                    let bound = path.last().filter(|s| *s != "self").cloned();
                    let bound = bound.or_else(|| prefix.last().cloned());
                    if path.last().map(String::as_str) == Some("self") {
                        path.pop();
                    }
                    out.push((path, bound));
                }
                return;
            }
        }
    }
}

fn parse(path: &Path, module: Vec<String>) -> SourceFile {
    let src = std::fs::read_to_string(path).unwrap();
    let toks = tokens(&src);
    let mut references = Vec::new();
    let mut inline_modules = Vec::new();
    let mut test_modules = Vec::new();
    // Set by `cfg(test)`, taken by the next `mod` or `use`, dropped at the next `;`, `{` or `}`.
    let mut cfg_test = false;
    // The inline module stack: (module path, the brace depth its body opened at).
    let mut stack: Vec<(Vec<String>, usize)> = vec![(module.clone(), 0)];
    let mut depth = 0usize;
    let mut i = 0;
    let ident = |k: usize| match toks.get(k) {
        Some((Token::Ident(s), _)) => Some(s.as_str()),
        _ => None,
    };
    while i < toks.len() {
        let context = stack.last().unwrap().0.clone();
        match &toks[i].0 {
            Token::Ident(word) if word == "cfg" && toks.get(i + 1).map(|t| &t.0) == Some(&Token::Other(b'(')) && ident(i + 2) == Some("test") && toks.get(i + 3).map(|t| &t.0) == Some(&Token::Other(b')')) => {
                cfg_test = true;
                i += 4;
            }
            Token::Ident(word) if word == "mod" && ident(i + 1).is_some() && toks.get(i + 2).map(|t| &t.0) == Some(&Token::Semi) => {
                if std::mem::take(&mut cfg_test) {
                    test_modules.push([context.clone(), vec![ident(i + 1).unwrap().to_string()]].concat());
                }
                i += 3;
            }
            Token::Semi => {
                cfg_test = false;
                i += 1;
            }
            Token::Open => {
                cfg_test = false;
                depth += 1;
                i += 1;
            }
            Token::Close => {
                cfg_test = false;
                if stack.len() > 1 && stack.last().unwrap().1 == depth {
                    stack.pop();
                }
                depth = depth.saturating_sub(1);
                i += 1;
            }
            Token::Ident(word) if word == "mod" && ident(i + 1).is_some() && toks.get(i + 2).map(|t| &t.0) == Some(&Token::Open) => {
                let mut inner = context.clone();
                inner.push(ident(i + 1).unwrap().to_string());
                inline_modules.push(inner.clone());
                if std::mem::take(&mut cfg_test) {
                    test_modules.push(inner.clone());
                }
                depth += 1;
                stack.push((inner, depth));
                i += 3;
            }
            Token::Ident(word) if word == "use" => {
                let line = toks[i].1;
                let public_use = i > 0 && (ident(i - 1) == Some("pub") || toks[i - 1].0 == Token::Other(b')') && (2..=4).any(|k| i >= k && ident(i - k) == Some("pub")));
                let test_use = std::mem::take(&mut cfg_test);
                i += 1;
                let mut trees = Vec::new();
                use_tree(&toks, &mut i, &[], &mut trees);
                while i < toks.len() && toks[i].0 != Token::Semi {
                    i += 1;
                }
                for (segments, binds) in trees {
                    references.push(Reference { line, context: context.clone(), segments, public_use, binds, test: test_use });
                }
            }
            Token::Ident(first) if toks.get(i + 1).map(|t| &t.0) == Some(&Token::PathSep) && (i == 0 || toks[i - 1].0 != Token::PathSep) => {
                let line = toks[i].1;
                let mut segments = vec![first.clone()];
                let mut j = i + 1;
                while toks.get(j).map(|t| &t.0) == Some(&Token::PathSep) {
                    match ident(j + 1) {
                        Some(s) => segments.push(s.to_string()),
                        None => break,
                    }
                    j += 2;
                }
                references.push(Reference { line, context, segments, public_use: false, binds: None, test: false });
                i = j;
            }
            _ => i += 1,
        }
    }
    SourceFile { path: path.to_path_buf(), module, references, inline_modules, test_modules }
}

/// The layers lib.rs's doc lists, lowest first: lines `//! N. `a`, `b` — why`; modules on one
/// line are peers that may not import each other.
fn documented_layers(lib_rs: &str) -> BTreeMap<String, usize> {
    let mut layers = BTreeMap::new();
    for line in lib_rs.lines() {
        let Some(text) = line.strip_prefix("//!").map(str::trim) else { continue };
        let Some((number, rest)) = text.split_once(". ") else { continue };
        let Ok(number) = number.parse::<usize>() else { continue };
        let names = rest.split(" — ").next().unwrap();
        for name in names.split('`').skip(1).step_by(2) {
            layers.insert(name.to_string(), number);
        }
    }
    layers
}

struct Crate {
    files: Vec<SourceFile>,
    file_of_module: BTreeMap<Vec<String>, usize>,
    modules: BTreeSet<Vec<String>>,
}

impl Crate {
    /// The absolute module path a reference names, or None for an external crate or a local item.
    fn absolute(&self, file: &SourceFile, r: &Reference) -> Option<Vec<String>> {
        let mut segments = r.segments.as_slice();
        let mut base = match segments.first().map(String::as_str) {
            Some("crate") => {
                segments = &segments[1..];
                vec![]
            }
            Some("self") => {
                segments = &segments[1..];
                r.context.clone()
            }
            Some("super") => {
                let mut base = r.context.clone();
                while segments.first().map(String::as_str) == Some("super") {
                    base.pop();
                    segments = &segments[1..];
                }
                base
            }
            Some(first) => {
                let mut child = r.context.clone();
                child.push(first.to_string());
                if self.modules.contains(&child) {
                    r.context.clone()
                } else if let Some(bound) = self.bound_name(file, &r.context, first) {
                    segments = &segments[1..];
                    bound
                } else {
                    return None;
                }
            }
            None => return None,
        };
        base.extend(segments.iter().cloned());
        Some(base)
    }

    /// What a `use` in this file bound `name` to (so `train::geometry::x()` after `use crate::train`
    /// counts as naming `train::geometry`).
    fn bound_name(&self, file: &SourceFile, context: &[String], name: &str) -> Option<Vec<String>> {
        file.references
            .iter()
            .filter(|u| u.binds.as_deref() == Some(name) && u.context == context)
            .find_map(|u| {
                let first = u.segments.first()?;
                if matches!(first.as_str(), "crate" | "self" | "super") || self.modules.contains(&[u.context.clone(), vec![first.clone()]].concat()) {
                    self.absolute(file, &Reference { binds: None, ..u.clone() })
                } else {
                    None
                }
            })
    }

    /// The file that defines what an absolute path names, following `pub use` re-exports.
    fn defining_file(&self, path: &[String], hops: usize) -> Option<usize> {
        let (prefix_len, &file) = (0..=path.len()).rev().find_map(|n| self.file_of_module.get(&path[..n]).map(|f| (n, f)))?;
        let item = path.get(prefix_len);
        if hops < 8 && path.len() == prefix_len + 1 {
            let f = &self.files[file];
            for r in f.references.iter().filter(|r| r.public_use && r.binds.as_deref() == item.map(String::as_str)) {
                if let Some(target) = self.absolute(f, r) {
                    return self.defining_file(&target, hops + 1).or(Some(file));
                }
            }
        }
        Some(file)
    }
}

fn load(src_dir: &Path) -> Crate {
    let mut paths = Vec::new();
    rust_files(src_dir, &mut paths);
    let mut files: Vec<SourceFile> = paths.iter().map(|p| parse(p, module_of(src_dir, p))).collect();
    let test_modules: Vec<Vec<String>> = files.iter().flat_map(|f| f.test_modules.iter().cloned()).collect();
    for f in &mut files {
        for r in &mut f.references {
            r.test |= test_modules.iter().any(|t| r.context.starts_with(t));
        }
    }
    let file_of_module = files.iter().enumerate().map(|(i, f)| (f.module.clone(), i)).collect();
    let modules = files.iter().flat_map(|f| std::iter::once(f.module.clone()).chain(f.inline_modules.iter().cloned())).collect();
    Crate { files, file_of_module, modules }
}

fn display(path: &Path) -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    path.strip_prefix(root).unwrap_or(path).display().to_string()
}

/// One file naming something another file defines.
struct Edge {
    from: usize,
    line: usize,
    named: String,
    to: usize,
    /// A folder's front door re-exporting its own children: not a dependency of its own.
    reexport: bool,
    test: bool,
}

fn edges(krate: &Crate) -> Vec<Edge> {
    let mut out = Vec::new();
    for (from, f) in krate.files.iter().enumerate() {
        for r in &f.references {
            let Some(target) = krate.absolute(f, r) else { continue };
            let Some(to) = krate.defining_file(&target, 0) else { continue };
            if to != from {
                let reexport = r.public_use && target.starts_with(&f.module) && target.len() > f.module.len();
                out.push(Edge { from, line: r.line, named: target.join("::"), to, reexport, test: r.test });
            }
        }
    }
    out
}

/// Test code that names a higher layer, each with its reason: (file, path prefix, why).
/// Library code has no exceptions.
const TEST_EXCEPTIONS: &[(&str, &str, &str)] = &[(
    "src/train/linear_start.rs",
    "eval::quality_bar",
    "its test checks that training step zero is the quality bar's linear baseline exactly",
)];

fn crate_src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

#[test]
fn imports_follow_the_documented_layers() {
    let problems = layer_problems(&crate_src(), TEST_EXCEPTIONS);
    assert!(problems.is_empty(), "imports against src/lib.rs's layer order:\n{}", problems.join("\n"));
}

#[test]
fn no_two_files_import_each_other() {
    let circles = circles(&crate_src());
    assert!(circles.is_empty(), "files that import each other:\n{}", circles.join("\n"));
}

fn layer_problems(src_dir: &Path, exceptions: &[(&'static str, &'static str, &str)]) -> Vec<String> {
    let krate = load(src_dir);
    let lib_rs = std::fs::read_to_string(src_dir.join("lib.rs")).unwrap();
    let layers = documented_layers(&lib_rs);
    assert!(!layers.is_empty(), "src/lib.rs's doc lists no layers (lines `//! N. `module`, …`)");
    let mut problems = BTreeSet::new();
    let top = |f: &SourceFile| f.module.first().cloned();
    for f in &krate.files {
        if let Some(m) = top(f) {
            if !layers.contains_key(&m) {
                problems.insert(format!("{}: module `{m}` is on no layer of src/lib.rs's doc", display(&f.path)));
            }
        }
    }
    let mut exceptions_used = BTreeSet::new();
    for Edge { from, line, named, to, test, .. } in edges(&krate) {
        let (Some(a), Some(b)) = (top(&krate.files[from]), top(&krate.files[to])) else { continue };
        if a == b {
            continue;
        }
        let (Some(&la), Some(&lb)) = (layers.get(&a), layers.get(&b)) else { continue };
        if lb >= la && test {
            if let Some(&(file, prefix, _)) = exceptions.iter().find(|(file, prefix, _)| display(&krate.files[from].path) == *file && named.starts_with(prefix)) {
                exceptions_used.insert((file, prefix));
                continue;
            }
        }
        if lb >= la {
            let why = if lb == la { "a peer on the same layer" } else { "a higher layer" };
            problems.insert(format!("{}:{line}: `{a}` (layer {la}) names `crate::{named}` in {}, {why} (layer {lb})", display(&krate.files[from].path), display(&krate.files[to].path)));
        }
    }
    for (file, prefix, _) in exceptions {
        if !exceptions_used.contains(&(*file, *prefix)) {
            problems.insert(format!("{file}: the exception for `{prefix}` is no longer needed; remove it from TEST_EXCEPTIONS"));
        }
    }
    problems.into_iter().collect()
}

/// Each circle of files, with the edges that close it.
fn circles(src_dir: &Path) -> Vec<String> {
    let krate = load(src_dir);
    let n = krate.files.len();
    let mut graph = vec![BTreeMap::<usize, (usize, String)>::new(); n];
    // A file's tests are its consumers, above every file they use (a model's test may train it).
    for Edge { from, line, named, to, reexport, test } in edges(&krate) {
        if !reexport && !test {
            graph[from].entry(to).or_insert((line, named));
        }
    }
    // Tarjan's strongly connected components: any component of two or more files is a circle.
    struct Walk<'a> {
        graph: &'a [BTreeMap<usize, (usize, String)>],
        index: Vec<Option<usize>>,
        low: Vec<usize>,
        on_stack: Vec<bool>,
        stack: Vec<usize>,
        next: usize,
        components: Vec<Vec<usize>>,
    }
    fn visit(w: &mut Walk, v: usize) {
        w.index[v] = Some(w.next);
        w.low[v] = w.next;
        w.next += 1;
        w.stack.push(v);
        w.on_stack[v] = true;
        for &u in w.graph[v].keys() {
            match w.index[u] {
                None => {
                    visit(w, u);
                    w.low[v] = w.low[v].min(w.low[u]);
                }
                Some(iu) if w.on_stack[u] => w.low[v] = w.low[v].min(iu),
                _ => {}
            }
        }
        if Some(w.low[v]) == w.index[v] {
            let mut component = Vec::new();
            loop {
                let u = w.stack.pop().unwrap();
                w.on_stack[u] = false;
                component.push(u);
                if u == v {
                    break;
                }
            }
            if component.len() > 1 {
                w.components.push(component);
            }
        }
    }
    let mut w = Walk { graph: &graph, index: vec![None; n], low: vec![0; n], on_stack: vec![false; n], stack: vec![], next: 0, components: vec![] };
    for v in 0..n {
        if w.index[v].is_none() {
            visit(&mut w, v);
        }
    }
    w
        .components
        .iter()
        .map(|c| {
            let members: BTreeSet<usize> = c.iter().copied().collect();
            let mut lines = vec![format!("circle: {}", c.iter().map(|&f| display(&krate.files[f].path)).collect::<Vec<_>>().join(" ↔ "))];
            for &f in c {
                for (to, (line, named)) in graph[f].iter().filter(|(to, _)| members.contains(to)) {
                    lines.push(format!("  {}:{line} names `crate::{named}` ({})", display(&krate.files[f].path), display(&krate.files[*to].path)));
                }
            }
            lines.join("\n")
        })
        .collect()
}

/// The checks on a made-up crate: a back arrow, a peer import, a circle, a test-only circle
/// (allowed) and a re-export through a front door (followed to the defining file).
#[test]
fn the_checks_find_back_arrows_and_circles() {
    let dir = tempdir("crate");
    let files = [
        ("lib.rs", "//! 1. `low`\n//! 2. `mid`, `side`\n//! 3. `high`\npub mod low; pub mod mid; pub mod side; pub mod high;\n"),
        ("low/mod.rs", "pub mod a; pub mod b;\npub use a::Thing;\n"),
        ("low/a.rs", "use super::b::other;\npub struct Thing;\n"),
        ("low/b.rs", "pub fn other() { crate::high::top(); }\n#[cfg(test)]\nmod tests { use super::super::a::Thing; }\n"),
        ("mid.rs", "use crate::low::Thing;\nuse crate::side::x;\n"),
        ("side.rs", "pub fn x() {}\n"),
        ("high.rs", "use crate::low::Thing;\npub fn top() {}\n"),
    ];
    for (name, text) in files {
        let path = dir.join("src").join(name);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, text).unwrap();
    }
    let src = dir.join("src");
    let problems = layer_problems(&src, &[]);
    assert_eq!(problems.len(), 2, "{problems:#?}");
    assert!(problems.iter().any(|p| p.contains("low/b.rs:1") && p.contains("crate::high::top") && p.contains("a higher layer")), "{problems:#?}");
    assert!(problems.iter().any(|p| p.contains("mid.rs:2") && p.contains("a peer on the same layer")), "{problems:#?}");
    let circles = circles(&src);
    assert_eq!(circles.len(), 1, "{circles:#?}");
    assert!(circles[0].contains("low/a.rs") && circles[0].contains("low/b.rs") && circles[0].contains("high.rs"), "{circles:#?}");
    assert!(!circles[0].contains("mid.rs"), "mid → low::Thing resolves to low/a.rs, not a circle: {circles:#?}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn the_scanner_reads_use_trees_inline_modules_and_literals() {
    let src = "use crate::{a::{b, c as d}, e::*};\nmod tests { use super::x; }\nfn f() { let s = \"crate::no\"; let r = r#\"crate::no\"#; let c = '\\''; crate::g::h(); }\n// crate::no\n";
    let dir = tempdir("scanner");
    let file = dir.join("m.rs");
    std::fs::write(&file, src).unwrap();
    let parsed = parse(&file, vec!["m".into()]);
    let seen: Vec<(String, String)> = parsed.references.iter().map(|r| (r.context.join("::"), r.segments.join("::"))).collect();
    let expect = [("m", "crate::a::b"), ("m", "crate::a::c"), ("m", "crate::e"), ("m::tests", "super::x"), ("m", "crate::g::h")];
    assert_eq!(seen, expect.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect::<Vec<_>>());
    assert_eq!(parsed.references[1].binds.as_deref(), Some("d"));
    let layers = documented_layers("//! Layers:\n//! 1. `error`, `runtime` — base\n//! 2. `io` — files; see `dataset`\n");
    assert_eq!(layers.into_iter().collect::<Vec<_>>(), vec![("error".into(), 1), ("io".into(), 2), ("runtime".into(), 1)]);
    std::fs::remove_dir_all(dir).unwrap();
}

fn tempdir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sdfm-layers-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

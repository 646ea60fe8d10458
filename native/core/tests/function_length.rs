//! No function in the core's library code runs past [`MAX_LINES`] lines (from its `fn` to its
//! closing brace): a reader should be able to hold one, and a long one is split into named steps.
//! Test code (`#[cfg(test)]` items, and files that are `#[cfg(test)]` modules) is not counted.
//! Files still waiting for their split are listed in [`NOT_YET`], each with its reason; the check
//! fails once one no longer needs its place there, so the list only shrinks.

mod common;

use common::source::{rust_files, tokens, Token};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

const MAX_LINES: usize = 120;

/// Paths under `src/` (a folder ends in `/`) whose long functions are split elsewhere.
const NOT_YET: &[(&str, &str)] = &[];

/// One function with a body: its name, the line of its `fn`, its length in lines.
#[derive(Debug, PartialEq)]
struct Function {
    name: String,
    line: usize,
    lines: usize,
}

/// The functions of one file outside `#[cfg(test)]` items, and the modules it declares as
/// `#[cfg(test)] mod x;` (their files are test code).
fn library_functions(src: &str) -> (Vec<Function>, Vec<String>) {
    let toks = tokens(src);
    let (mut functions, mut test_modules) = (Vec::new(), Vec::new());
    let at = |k: usize| toks.get(k).map(|t| &t.0);
    let ident = |k: usize| match at(k) {
        Some(Token::Ident(s)) => Some(s.as_str()),
        _ => None,
    };
    // The index of the brace closing the one opened at `open`.
    let closing = |open: usize| {
        let mut depth = 0usize;
        for (k, (t, _)) in toks.iter().enumerate().skip(open) {
            match t {
                Token::Open => depth += 1,
                Token::Close => {
                    depth -= 1;
                    if depth == 0 {
                        return k;
                    }
                }
                _ => {}
            }
        }
        toks.len() - 1
    };
    let mut cfg_test = false;
    let mut i = 0;
    while i < toks.len() {
        match &toks[i].0 {
            Token::Ident(w) if w == "cfg" && at(i + 1) == Some(&Token::Other(b'(')) && ident(i + 2) == Some("test") && at(i + 3) == Some(&Token::Other(b')')) => {
                cfg_test = true;
                i += 4;
            }
            Token::Ident(w) if w == "mod" && cfg_test && ident(i + 1).is_some() && at(i + 2) == Some(&Token::Semi) => {
                test_modules.push(ident(i + 1).unwrap().to_string());
                cfg_test = false;
                i += 3;
            }
            // A `#[cfg(test)]` item with a body (a test module, a test-only fn or impl): skipped.
            Token::Open if cfg_test => {
                cfg_test = false;
                i = closing(i) + 1;
            }
            Token::Semi => {
                cfg_test = false;
                i += 1;
            }
            Token::Ident(w) if w == "fn" && ident(i + 1).is_some() => {
                // The body is the first `{` outside the signature's brackets; `;` first: none.
                let (mut depth, mut k) = (0i32, i + 2);
                while k < toks.len() {
                    match &toks[k].0 {
                        Token::Other(b'(' | b'[') => depth += 1,
                        Token::Other(b')' | b']') => depth -= 1,
                        Token::Semi if depth == 0 => break,
                        Token::Open if depth == 0 => break,
                        _ => {}
                    }
                    k += 1;
                }
                if at(k) == Some(&Token::Open) && !std::mem::take(&mut cfg_test) {
                    let end = closing(k);
                    functions.push(Function { name: ident(i + 1).unwrap().to_string(), line: toks[i].1, lines: toks[end].1 - toks[i].1 + 1 });
                }
                // Functions nested in this one are counted in its lines, not again.
                cfg_test = false;
                i = if at(k) == Some(&Token::Open) { closing(k) + 1 } else { k + 1 };
            }
            _ => i += 1,
        }
    }
    (functions, test_modules)
}

/// The file a `mod name;` in `file` reads.
fn module_file(file: &Path, name: &str) -> PathBuf {
    let stem = file.file_stem().unwrap().to_string_lossy();
    let dir = if stem == "mod" || stem == "lib" { file.parent().unwrap().to_path_buf() } else { file.with_extension("") };
    let flat = dir.join(format!("{name}.rs"));
    if flat.exists() {
        flat
    } else {
        dir.join(name).join("mod.rs")
    }
}

/// Every library function of the crate under `src_dir` longer than `max` lines, as
/// `path:line fn name: N lines`, and which `not_yet` entries held one.
fn long_functions(src_dir: &Path, max: usize, not_yet: &[(&str, &str)]) -> (Vec<String>, BTreeSet<String>) {
    let mut files = Vec::new();
    rust_files(src_dir, &mut files);
    let parsed: Vec<(PathBuf, Vec<Function>, Vec<String>)> = files
        .iter()
        .map(|f| {
            let (functions, test_modules) = library_functions(&std::fs::read_to_string(f).unwrap());
            (f.clone(), functions, test_modules)
        })
        .collect();
    let test_files: BTreeSet<PathBuf> = parsed.iter().flat_map(|(f, _, mods)| mods.iter().map(move |m| module_file(f, m))).collect();
    let (mut long, mut held) = (Vec::new(), BTreeSet::new());
    for (file, functions, _) in &parsed {
        // A test module's own submodules are test code too.
        if test_files.iter().any(|t| file == t || (t.ends_with("mod.rs") && file.starts_with(t.parent().unwrap()))) {
            continue;
        }
        let rel = file.strip_prefix(src_dir).unwrap().to_string_lossy().replace('\\', "/");
        for f in functions.iter().filter(|f| f.lines > max) {
            match not_yet.iter().find(|(path, _)| if path.ends_with('/') { rel.starts_with(path) } else { rel == *path }) {
                Some((path, _)) => {
                    held.insert(path.to_string());
                }
                None => long.push(format!("src/{rel}:{} fn {}: {} lines", f.line, f.name, f.lines)),
            }
        }
    }
    (long, held)
}

#[test]
fn no_library_function_is_longer_than_the_limit() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let (long, held) = long_functions(&src, MAX_LINES, NOT_YET);
    assert!(long.is_empty(), "functions longer than {MAX_LINES} lines (split each into named steps):\n{}", long.join("\n"));
    let stale: Vec<&str> = NOT_YET.iter().map(|(p, _)| *p).filter(|p| !held.contains(*p)).collect();
    assert!(stale.is_empty(), "no function past {MAX_LINES} lines is left in {stale:?}: remove them from NOT_YET");
}

/// The scanner on a made-up file: signatures with `;` in brackets, a body-less trait method,
/// nested functions, strings with braces, and test code left out.
#[test]
fn the_scanner_measures_functions_and_skips_test_code() {
    let src = "trait T { fn declared(&self) -> [u8; 4]; }\nfn long(x: [f32; 3]) -> [u8; 2] {\n    let s = \"{ not a brace\";\n    fn inner() {}\n}\n#[cfg(test)]\nmod tests {\n    fn in_tests() {\n    }\n}\n#[cfg(test)]\nmod fixtures;\n#[cfg(test)]\nfn helper(x: [u8; 2]) {}\nfn after() { }\n";
    let (functions, test_modules) = library_functions(src);
    let seen: Vec<(&str, usize, usize)> = functions.iter().map(|f| (f.name.as_str(), f.line, f.lines)).collect();
    assert_eq!(seen, [("long", 2, 4), ("after", 15, 1)]);
    assert_eq!(test_modules, ["fixtures"]);
}

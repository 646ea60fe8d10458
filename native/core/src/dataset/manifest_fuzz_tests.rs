//! Hostile manifests (TOML and JSON): truncations, byte flips, deep nesting, and every value
//! swapped for a hostile one (huge and negative numbers, NaN, infinities, wrong types) must give
//! an error naming the manifest (or the file or field it points at) or a build that succeeds —
//! never a panic, and never a dataset file left behind by a failed build.

use super::build::{build, BuildOptions};
use super::generic::{read_manifest, FolderOptions, FolderSource};
use super::testing::{generic_folder, grid};
use crate::progress::Silent;
use proptest::prelude::*;
use std::path::Path;

const TOML: &str = "expressions = [\"e0\", \"e1\"]\nsubjects = [\"subject_0\", \"subject_1\", \"subject_2\"]\nunit = \"mm\"\nstable_vertices = [0, 1, 2, 5]\n\n[splits]\ntrain = [\"subject_0\", \"subject_1\"]\ntest = [\"subject_2\"]\n";
const JSON: &str = "{\"expressions\": [\"e0\", \"e1\"], \"subjects\": [\"subject_0\", \"subject_1\", \"subject_2\"], \"unit\": \"mm\",\n \"stable_vertices\": [0, 1, 2, 5],\n \"splits\": {\"train\": [\"subject_0\", \"subject_1\"], \"validation\": [], \"test\": [\"subject_2\"]},\n \"landmarks\": {\"layout\": \"ibug68\", \"vertices\": [0, 3], \"image_size\": [64, 64]}}\n";

/// Values a hostile manifest may hold where a number, string or list belongs.
const HOSTILE: &[&str] = &[
    "-1", "4294967296", "18446744073709551616", "1e309", "nan", "inf", "-inf", "NaN", "1e-400", "0.5", "99999999999999999999999",
    "\"\"", "\"neutral\"", "\"e0\"", "\"../../etc\"", "[]", "{}", "[[]]", "true", "null", "\"\\u0000\"", "[0, 0, 0]", "[4294967295]",
];

#[derive(Clone, Debug)]
enum Mutation {
    Truncate(prop::sample::Index),
    Flips(Vec<(prop::sample::Index, u8)>),
    /// The k-th value token (number, string or list) replaced by a hostile value.
    Swap(Vec<(prop::sample::Index, prop::sample::Index)>),
    /// A value nested `depth` lists deep.
    Nest(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        any::<prop::sample::Index>().prop_map(Mutation::Truncate),
        proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6).prop_map(Mutation::Flips),
        proptest::collection::vec((any::<prop::sample::Index>(), any::<prop::sample::Index>()), 1..4).prop_map(Mutation::Swap),
        (any::<usize>(), prop_oneof![1usize..40, Just(200), Just(5_000), Just(50_000)]).prop_map(|(at, d)| Mutation::Nest(at, d)),
    ]
}

/// Byte ranges of value tokens: quoted strings and bare numbers.
fn values(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let (mut out, mut i) = (Vec::new(), 0);
    while i < b.len() {
        if b[i] == b'"' {
            let end = text[i + 1..].find('"').map_or(b.len(), |e| i + 2 + e);
            // Keys (followed by ':' in JSON) stay: the schema rejects unknown ones anyway.
            if !text[end..].trim_start().starts_with(':') {
                out.push((i, end));
            }
            i = end;
        } else if b[i].is_ascii_digit() {
            let end = text[i..].find(|c: char| !c.is_ascii_digit()).map_or(b.len(), |e| i + e);
            out.push((i, end));
            i = end;
        } else {
            i += 1;
        }
    }
    out
}

fn mutate(text: &str, m: &Mutation) -> Vec<u8> {
    let mut b = text.as_bytes().to_vec();
    match m {
        Mutation::Truncate(cut) => b.truncate(cut.index(b.len())),
        Mutation::Flips(flips) => flips.iter().for_each(|(at, v)| {
            let i = at.index(b.len());
            b[i] = *v;
        }),
        Mutation::Swap(swaps) => {
            let mut t = text.to_string();
            for (which, hostile) in swaps {
                let spans = values(&t);
                let (s, e) = spans[which.index(spans.len())];
                t.replace_range(s..e, HOSTILE[hostile.index(HOSTILE.len())]);
            }
            b = t.into_bytes();
        }
        Mutation::Nest(at, depth) => {
            let spans = values(text);
            let (s, e) = spans[at % spans.len()];
            let nested = format!("{}{}{}", "[".repeat(*depth), &text[s..e], "]".repeat(*depth));
            b = [text[..s].as_bytes(), nested.as_bytes(), text[e..].as_bytes()].concat();
        }
    }
    b
}

/// Three subjects of a 4×3 grid with `e0`, `e1`, and landmark files for the JSON manifest.
fn folder(root: &Path) {
    generic_folder(root, &grid(4, 3), 3, 2);
    for s in 0..3 {
        for stem in ["neutral", "e0", "e1"] {
            std::fs::write(root.join(format!("subject_{s}/{stem}.landmarks.txt")), "10 12\n30 31\n").unwrap();
        }
    }
}

fn exercise(bytes: &[u8], ext: &str) {
    let outs = tempfile::tempdir().unwrap(); // builds refuse outputs inside their input folder
    let dir = tempfile::tempdir().unwrap();
    folder(dir.path());
    let manifest = dir.path().join(format!("fuzzed_manifest.{ext}"));
    std::fs::write(&manifest, bytes).unwrap();
    let out = outs.path().join("out.sdfmdata");
    match read_manifest(&manifest) {
        Err(e) => assert!(e.to_string().contains("fuzzed_manifest"), "error does not name the manifest: {e}"),
        Ok(_) => {
            let r = FolderSource::open(dir.path(), Some(&manifest), &FolderOptions::default()).and_then(|src| build(&src, &out, &BuildOptions::default(), &Silent));
            match r {
                // A manifest that reads may still name what is not there: the error says what.
                Err(e) => {
                    assert!(!out.exists(), "a failed build left a dataset file");
                    let msg = e.to_string();
                    assert!(msg.contains(&dir.path().display().to_string()) || msg.contains('\'') || msg.contains(':'), "unhelpful error: {msg}");
                }
                Ok(_) => assert!(crate::dataset::Dataset::open(&out).is_ok()),
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(64), ..ProptestConfig::default() })]

    #[test]
    fn mutated_toml_and_json_manifests_never_panic(json in any::<bool>(), m in mutation()) {
        let (text, ext) = if json { (JSON, "json") } else { (TOML, "toml") };
        exercise(&mutate(text, &m), ext);
    }
}

#[test]
fn the_unmutated_manifests_build() {
    let outs = tempfile::tempdir().unwrap(); // builds refuse outputs inside their input folder
    for (text, ext) in [(TOML, "toml"), (JSON, "json")] {
        let dir = tempfile::tempdir().unwrap();
        folder(dir.path());
        let manifest = dir.path().join(format!("m.{ext}"));
        std::fs::write(&manifest, text).unwrap();
        let src = FolderSource::open(dir.path(), Some(&manifest), &FolderOptions::default()).unwrap();
        build(&src, &outs.path().join("out.sdfmdata"), &BuildOptions::default(), &Silent).unwrap();
    }
}

#[test]
fn deeply_nested_values_are_an_error_not_a_stack_overflow() {
    for (text, ext) in [(TOML, "toml"), (JSON, "json")] {
        let dir = tempfile::tempdir().unwrap();
        let manifest = dir.path().join(format!("deep.{ext}"));
        std::fs::write(&manifest, mutate(text, &Mutation::Nest(0, 50_000))).unwrap();
        let e = read_manifest(&manifest).unwrap_err().to_string();
        assert!(e.contains("deep."), "{e}");
    }
}

/// The planner: any subset of expression files removed (or replaced by a folder), and any
/// expression list (names present, absent, empty, duplicated), must give a dataset or an error
/// naming what is wrong, never a panic (issue #25: a missing expression panicked the build).
fn plan_case(removed: &[(usize, usize, bool)], listed: &[usize]) {
    let outs = tempfile::tempdir().unwrap(); // builds refuse outputs inside their input folder
    let dir = tempfile::tempdir().unwrap();
    generic_folder(dir.path(), &grid(4, 3), 3, 3);
    for &(s, e, as_folder) in removed {
        let p = dir.path().join(format!("subject_{}/e{}.obj", s % 3, e % 3));
        let _ = std::fs::remove_file(&p);
        if as_folder {
            let _ = std::fs::create_dir_all(&p);
        }
    }
    let names = ["e0", "e1", "e2", "wink", "", "neutral", "a,b"];
    if !listed.is_empty() {
        let list: Vec<String> = listed.iter().map(|&i| format!("\"{}\"", names[i % names.len()])).collect();
        std::fs::write(dir.path().join("manifest.toml"), format!("expressions = [{}]\n", list.join(", "))).unwrap();
    }
    let out = outs.path().join("out.sdfmdata");
    match FolderSource::open(dir.path(), None, &FolderOptions::default()).and_then(|src| build(&src, &out, &BuildOptions::default(), &Silent)) {
        Ok(_) => assert!(crate::dataset::Dataset::open(&out).is_ok()),
        Err(e) => {
            assert!(!out.exists(), "a failed build left a dataset file");
            let msg = e.to_string();
            assert!(msg.contains(&dir.path().display().to_string()), "the error names no file: {msg}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(32), ..ProptestConfig::default() })]

    #[test]
    fn the_planner_never_panics_on_missing_shapes_or_odd_lists(removed in proptest::collection::vec((0usize..3, 0usize..3, any::<bool>()), 0..6), listed in proptest::collection::vec(0usize..7, 0..5)) {
        plan_case(&removed, &listed);
    }
}

// `include!`d by the build scripts (the version built against) and by core/src/runtime.rs (the
// version loaded): PyPI's torch writes `__version__ = '2.15.0+cu130'` into torch/version.py,
// one folder above its lib/.
fn torch_version_next_to(lib: &std::path::Path) -> Option<String> {
    let text = std::fs::read_to_string(lib.join("..").join("version.py")).ok()?;
    text.lines()
        .find_map(|l| l.strip_prefix("__version__ = ").map(|v| v.trim_matches(['\'', '"']).to_string()))
}

//! Benchmark (not a test): what the whole-file checksum costs when a tensor file is opened —
//! `TensorFile::read` (read into memory, checked) and `TensorFile::open` (mapped, checked, pages
//! then touched) against the plain read of the same bytes, alternated in one run
//! (`sdfm::bench::checksum`). Prints a table; with `--json`, a last line with every figure
//! (scripts/bench.sh's checksum section reads it).
//!
//!     cargo run --release -p sdfm --example bench_checksum -- FILE [--rounds N] [--json]

fn main() -> sdfm::Result<()> {
    let (mut path, mut rounds, mut json) = (None, 5, false);
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--json" => json = true,
            "--rounds" => rounds = args.next().and_then(|n| n.parse().ok()).unwrap_or(rounds),
            _ => path = Some(a),
        }
    }
    let Some(path) = path else {
        eprintln!("usage: bench_checksum FILE [--rounds N] [--json]");
        std::process::exit(2);
    };
    let c = sdfm::bench::checksum::checksum_cost(std::path::Path::new(&path), rounds)?;
    let gb = c.bytes as f64 / 1e9;
    println!("{path}: {:.2} GB, {} alternated rounds, best (median)", gb, c.plain_read.runs);
    for (what, t) in [("plain read", c.plain_read), ("TensorFile::read (checked)", c.checked_read), ("plain mapping, pages touched", c.plain_map), ("TensorFile::open (checked), pages touched", c.checked_map)] {
        println!("  {what:<42} {:>8.1} ms ({:.1} ms)  {:.2} GB/s", t.best_s * 1e3, t.median_s * 1e3, gb / t.best_s);
    }
    println!("checked / plain: read {:.3}, mapped {:.3}", c.read_ratio, c.map_ratio);
    if json {
        println!("{}", serde_json::to_string(&c).expect("serialises"));
    }
    Ok(())
}

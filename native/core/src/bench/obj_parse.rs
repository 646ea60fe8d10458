//! Benchmark (not a test; its binary is `native/core/examples/bench_obj_parse.rs`): parsing 49k-vertex OBJs (quads with UVs, as face scans are written),
//! alone and with the template known (its UVs and faces taken where a file repeats them, as `dataset build` parses), against reading the same bytes, from the page cache and cold (evicted with `dd iflag=nocache`),
//! on 1 thread and on N (all cores); the same mesh as binary and ASCII PLY; then a whole
//! `dataset build` of a generic folder of such OBJs on 1 and N threads.
//! Prints shapes/s and MB/s; CPU seconds beside wall time, since the machine may be shared; with
//! `--json`, a last line with every row (scripts/bench.sh's data section reads it).
//!
//! ```text
//! cargo run --release -p sdfm --example bench_obj_parse [-- SHAPES] [--json]
//! ```
//!
//! Instruction counts (cachegrind; the machine is shared, so wall times are noisy):
//!
//! ```text
//! bench_obj_parse --write-samples DIR
//! valgrind --tool=cachegrind bench_obj_parse --parse DIR/bench_1.obj [--known DIR/bench_0.obj] 0|1
//! ```

use rayon::prelude::*;
use crate::dataset::build::BuildOptions;
use crate::dataset::presets::{build_folder, FolderImport};
use crate::io::obj::{parse_obj, parse_obj_with_known_sections, read_obj_template, read_obj_with_known_sections, write_obj_to, KnownSections};
use crate::io::ply::parse_ply;
use crate::mesh::Mesh;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// This process's user + system CPU seconds (Linux /proc; clock ticks at the usual 100 Hz).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit_once(')').map_or("", |(_, r)| r).split_whitespace().collect();
    let tick = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

/// Drops `paths` from the page cache (posix_fadvise DONTNEED through GNU dd); false if dd failed.
fn evict(paths: &[PathBuf]) -> bool {
    paths.iter().all(|p| {
        // Dirty pages cannot be dropped: write them back first.
        std::fs::File::open(p).and_then(|f| f.sync_all()).is_ok()
            && std::process::Command::new("dd")
            .arg(format!("if={}", p.display()))
            .args(["iflag=nocache", "count=0", "status=none"])
            .status()
            .is_ok_and(|s| s.success())
    })
}

/// Wall and CPU seconds of `f`.
fn timed<T>(f: impl FnOnce() -> T) -> (T, f64, f64) {
    let (t, c) = (Instant::now(), cpu_seconds());
    let out = f();
    (out, t.elapsed().as_secs_f64(), cpu_seconds() - c)
}

/// The 49,062-vertex grid (222 × 221) with UVs, deformed by `k` so every shape differs.
fn shape(k: usize) -> Mesh {
    let (nx, ny) = (222, 221);
    let mut m = Mesh::default();
    for y in 0..ny {
        for x in 0..nx {
            let (u, v) = (x as f32 / (nx - 1) as f32, y as f32 / (ny - 1) as f32);
            // Expression e = k % 8 moves the lower half in its own pattern (independent shapes).
            let (lower, e) = ((1.0 - 2.0 * v).max(0.0), (k % 8) as f32);
            let wave = (u * (e + 1.0) * 2.7 + e).sin();
            m.positions.push([u * 180.0 - 90.0 + e.min(1.0) * 3.0 * lower * wave, v * 240.0 - 120.0 - e * 2.0 * lower, 40.0 * ((u * 3.1).sin() * (v * 2.3).cos()) + (k / 8) as f32 * 0.5]);
            m.uvs.push([u, v]);
        }
    }
    m
}

/// The OBJ text of `m` with quad faces `f v/vt …`.
fn obj_text(m: &Mesh) -> Vec<u8> {
    let (nx, ny) = (222, 221);
    let mut text = Vec::new();
    write_obj_to(&mut text, m).unwrap();
    for y in 0..ny - 1 {
        for x in 0..nx - 1 {
            let i = y * nx + x + 1;
            let (a, b, c, d) = (i, i + 1, i + 1 + nx, i + nx);
            text.extend(format!("f {a}/{a} {b}/{b} {c}/{c} {d}/{d}\n").as_bytes());
        }
    }
    text
}

/// `m` as a typical exporter writes it (Blender, Maya): fixed 6-decimal `v` and `vt`, 4-decimal
/// unit `vn`, material and smoothing lines, quads `f v/vt/vn …`.
fn tool_obj_text(m: &Mesh) -> Vec<u8> {
    let (nx, ny) = (222, 221);
    let mut t = String::from("# Blender 3.6.0\nmtllib head.mtl\no head\n");
    use std::fmt::Write;
    for p in &m.positions {
        writeln!(t, "v {:.6} {:.6} {:.6}", p[0] / 100.0, p[1] / 100.0, p[2] / 100.0).unwrap();
    }
    for uv in &m.uvs {
        writeln!(t, "vt {:.6} {:.6}", uv[0], uv[1]).unwrap();
    }
    for p in &m.positions {
        let (x, y) = (p[0] / 120.0, p[1] / 160.0);
        let z = (1.0 - x * x - y * y).max(0.0).sqrt();
        writeln!(t, "vn {:.4} {:.4} {:.4}", x, y, z).unwrap();
    }
    t.push_str("usemtl skin\ns 1\n");
    for y in 0..ny - 1 {
        for x in 0..nx - 1 {
            let i = y * nx + x + 1;
            let (a, b, c, d) = (i, i + 1, i + 1 + nx, i + nx);
            writeln!(t, "f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c} {d}/{d}/{d}").unwrap();
        }
    }
    t.into_bytes()
}

/// Writes the instruction-count samples into `dir`: the bench's OBJ and a tool-written one, each
/// as two shapes of one topology (`*_0.obj` the template, `*_1.obj`) and as cumulative cuts by
/// line kind (`*_cut_v.obj` only `v`, `*_cut_vt.obj` `v` + `vt`, …), so the cost of one kind is a
/// difference of two counts: see scripts/bench/notes.md.
fn write_samples(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    for (name, text) in [("bench", obj_text as fn(&Mesh) -> Vec<u8>), ("tool", tool_obj_text)] {
        for k in 0..2 {
            std::fs::write(dir.join(format!("{name}_{k}.obj")), text(&shape(k))).unwrap();
        }
        let all = String::from_utf8(text(&shape(0))).unwrap();
        let mut kept = String::new();
        for kind in ["v", "vt", "vn", "f"] {
            let before = kept.len();
            kept.extend(all.lines().filter(|l| l.split(' ').next() == Some(kind)).flat_map(|l| [l, "\n"]));
            if kept.len() > before {
                std::fs::write(dir.join(format!("{name}_cut_{kind}.obj")), &kept).unwrap();
            }
        }
    }
}

/// `--parse FILE [--known TEMPLATE] REPS`: parses FILE REPS times (with TEMPLATE known)
/// and nothing else, for instruction counts: the count at REPS = 1 minus the one at REPS = 0 is
/// one parse (the template's own parse, when given, is in both).
fn parse_only(args: &[String]) {
    let value = |flag: &str| args.iter().position(|a| a == flag).map(|i| PathBuf::from(&args[i + 1]));
    let file = value("--parse").expect("--parse FILE");
    let reps: usize = args.last().and_then(|a| a.parse().ok()).unwrap_or(1);
    let known = value("--known").map(|t| read_obj_template(&t).unwrap().1.expect("the template has a face section"));
    let bytes = std::fs::read(&file).unwrap();
    for _ in 0..reps {
        let m = match &known {
            Some(k) => parse_obj_with_known_sections(&bytes, &file, k),
            None => parse_obj(&bytes, &file),
        };
        std::hint::black_box(m.unwrap());
    }
}

/// `m` with quad faces as PLY (x y z u v floats, uchar/int index lists), binary or ASCII.
fn ply_bytes(m: &Mesh, binary: bool) -> Vec<u8> {
    let (nx, ny) = (222, 221);
    let faces = (nx - 1) * (ny - 1);
    let format = if binary { "binary_little_endian" } else { "ascii" };
    let mut b = format!("ply\nformat {format} 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty float u\nproperty float v\nelement face {faces}\nproperty list uchar int vertex_indices\nend_header\n", m.positions.len()).into_bytes();
    for (p, t) in m.positions.iter().zip(&m.uvs) {
        if binary {
            [p[0], p[1], p[2], t[0], t[1]].iter().for_each(|x| b.extend(x.to_le_bytes()));
        } else {
            b.extend(format!("{} {} {} {} {}\n", p[0], p[1], p[2], t[0], t[1]).as_bytes());
        }
    }
    for y in 0..ny - 1 {
        for x in 0..nx - 1 {
            let i = (y * nx + x) as i32;
            let q = [i, i + 1, i + 1 + nx as i32, i + nx as i32];
            if binary {
                b.push(4);
                q.iter().for_each(|x| b.extend(x.to_le_bytes()));
            } else {
                b.extend(format!("4 {} {} {} {}\n", q[0], q[1], q[2], q[3]).as_bytes());
            }
        }
    }
    b
}

/// Prints one row and records it for `--json`.
struct Rows(Vec<serde_json::Value>);

impl Rows {
    fn row(&mut self, what: &str, shapes: usize, mb: f64, wall: f64, cpu: f64) {
        println!("{what:<48} {:>7.1} shapes/s {:>7.0} MB/s   (CPU {:>6.1} ms/shape)", shapes as f64 / wall, mb / wall, cpu * 1e3 / shapes as f64);
        self.0.push(serde_json::json!({"what": what, "shapes": shapes, "mb": mb, "wall_s": wall, "cpu_s": cpu, "shapes_per_s": shapes as f64 / wall, "mb_per_s": mb / wall}));
    }
}

/// `f` on a pool of `threads` rayon threads (everything it parallelises runs there).
fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool").install(f)
}


/// The benchmark's command line: `--write-samples DIR`, `--parse FILE [--known T] REPS`, or
/// `[SHAPES] [--json]` for the whole run.
pub fn run(args: &[String]) {
    if let Some(i) = args.iter().position(|a| a == "--write-samples") {
        return write_samples(Path::new(&args[i + 1]));
    }
    if args.iter().any(|a| a == "--parse") {
        return parse_only(args);
    }
    let json = args.iter().any(|a| a == "--json");
    let shapes: usize = args.iter().find_map(|s| s.parse().ok()).unwrap_or(48);
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
    let dir = tempfile::tempdir().unwrap();
    let paths = write_generic_folder(dir.path(), shapes);
    let bytes_all: usize = paths.iter().map(|p| std::fs::metadata(p).unwrap().len() as usize).sum();
    let (n, mb) = (paths.len(), bytes_all as f64 / 1e6);
    let one = std::fs::read(&paths[0]).unwrap();
    let vertices = parse_obj(&one, Path::new("mem.obj")).unwrap().mesh.positions.len();
    println!("{n} OBJs of {vertices} vertices, {:.1} MB each, {mb:.0} MB in all; N = {threads} threads", one.len() as f64 / 1e6);
    let mut rows = Rows(Vec::new());
    let known = read_obj_template(&paths[0]).unwrap().1.expect("the template has a face section");
    memory_rows(&mut rows, &paths, &known, vertices);
    let read_all = || paths.par_iter().map(|p| std::fs::read(p).unwrap().len()).sum::<usize>();
    // As a dataset build reads them: every file after the template with the template known,
    // read-ahead hinted for the batch first and taken in that order (a build hints each subject's
    // shapes).
    let parse_all = || {
        crate::io::prefetch::read_ahead(paths.iter().map(PathBuf::as_path));
        crate::io::prefetch::map_in_order(&paths, |p| assert_eq!(read_obj_with_known_sections(p, Some(&known)).unwrap().positions.len(), vertices));
    };
    let (read_n, parse_1, parse_n) = page_cache_rows(&mut rows, &read_all, &parse_all, bytes_all, (n, mb), threads);
    let cold = cold_rows(&mut rows, &paths, &read_all, &parse_all, (n, mb), threads);
    let build_walls = build_rows(&mut rows, dir.path(), (n, mb), threads);
    if json {
        println!(
            "{}",
            serde_json::json!({
                "files": n, "vertices": vertices, "file_mb": one.len() as f64 / 1e6, "total_mb": mb, "threads": threads,
                "rows": rows.0,
                "parse_speedup": parse_1 / parse_n, "parse_over_page_cache_read": read_n / parse_n,
                "cold_parse_over_cold_read": cold.map(|(r, p)| r / p),
                "build_speedup": build_walls[0] / build_walls[1],
            })
        );
    }
}

/// A generic folder of `shapes` OBJs in `dir`: subjects of 8 static shapes (neutral + 7
/// expressions) and 8 dynamic frames; returns the files in the order written.
fn write_generic_folder(dir: &Path, shapes: usize) -> Vec<PathBuf> {
    let per_subject = 16;
    let subjects = shapes.div_ceil(per_subject).max(2);
    let mut paths = Vec::new();
    for s in 0..subjects {
        let sd = dir.join(format!("subject_{s}"));
        std::fs::create_dir_all(sd.join("dynamic/talk")).unwrap();
        for k in 0..per_subject {
            let name = match k {
                0 => sd.join("neutral.obj"),
                1..8 => sd.join(format!("e{k}.obj")),
                _ => sd.join(format!("dynamic/talk/{:04}.obj", k - 8)),
            };
            let mut m = shape(k + s * 8);
            if k >= 8 {
                m = shape((k - 8) % 8 + s * 8); // frames: the subject's own static shapes, reordered
            }
            std::fs::write(&name, obj_text(&m)).unwrap();
            paths.push(name);
        }
    }
    paths
}

/// Parsing from memory on one thread: an OBJ alone, with the template known (the build path: a
/// file repeating its UV run and faces skips them), and the same mesh as binary and ASCII PLY.
fn memory_rows(rows: &mut Rows, paths: &[PathBuf], known: &KnownSections, vertices: usize) {
    let reps = 8;
    for (what, bytes, template) in [("parse from memory, 1 thread", std::fs::read(&paths[0]).unwrap(), None), ("parse, template known, 1 thread", std::fs::read(&paths[1]).unwrap(), Some(known))] {
        let (_, wall, cpu) = timed(|| {
            (0..reps).for_each(|_| drop(match template {
                Some(k) => parse_obj_with_known_sections(&bytes, Path::new("mem.obj"), k).unwrap(),
                None => parse_obj(&bytes, Path::new("mem.obj")).unwrap(),
            }))
        });
        rows.row(what, reps, bytes.len() as f64 * reps as f64 / 1e6, wall, cpu);
        println!("{:<48} {:>7.0} MB/s of CPU time received", "  = per core", bytes.len() as f64 * reps as f64 / 1e6 / cpu.max(1e-9));
    }
    for binary in [true, false] {
        let ply = ply_bytes(&shape(0), binary);
        let (_, wall, cpu) = timed(|| (0..reps).for_each(|_| assert_eq!(parse_ply(&ply, Path::new("mem.ply")).unwrap().positions.len(), vertices)));
        rows.row(if binary { "PLY binary from memory, 1 thread" } else { "PLY ASCII from memory, 1 thread" }, reps, ply.len() as f64 * reps as f64 / 1e6, wall, cpu);
    }
}

/// Page cache: 1 vs N threads for reading alone and for reading + parsing, alternated twice
/// (best of each) so a burst of load from other users hits both. Returns the best walls of
/// reading on N threads and of parsing on 1 and on N.
fn page_cache_rows(rows: &mut Rows, read_all: &(dyn Fn() -> usize + Sync), parse_all: &(dyn Fn() + Sync), bytes_all: usize, (n, mb): (usize, f64), threads: usize) -> (f64, f64, f64) {
    let mut best = std::collections::BTreeMap::<(u8, usize), (f64, f64)>::new();
    let mut keep = |key, wall: f64, cpu| {
        let e = best.entry(key).or_insert((f64::MAX, 0.0));
        if wall < e.0 {
            *e = (wall, cpu);
        }
    };
    for _ in 0..2 {
        for t in [1, threads] {
            let (got, wall, cpu) = on_threads(t, || timed(read_all));
            assert_eq!(got, bytes_all);
            keep((0, t), wall, cpu);
            let (_, wall, cpu) = on_threads(t, || timed(parse_all));
            keep((1, t), wall, cpu);
        }
    }
    for ((kind, t), (wall, cpu)) in &best {
        let what = if *kind == 0 { "read bytes (page cache)" } else { "read + parse, template known (page cache)" };
        rows.row(&format!("{what}, {t} thread{}", if *t == 1 { "" } else { "s" }), n, mb, *wall, *cpu);
    }
    let (read_n, parse_1, parse_n) = (best[&(0, threads)].0, best[&(1, 1)].0, best[&(1, threads)].0);
    println!("  read + parse: {threads} threads / 1 thread speed-up {:.2}x; at {:.0} % of the page-cache read rate", parse_1 / parse_n, 100.0 * read_n / parse_n);
    (read_n, parse_1, parse_n)
}

/// Cold reads (the files evicted from the page cache first), when GNU dd can evict them: the
/// walls of reading and of reading + parsing.
fn cold_rows(rows: &mut Rows, paths: &[PathBuf], read_all: &dyn Fn() -> usize, parse_all: &dyn Fn(), (n, mb): (usize, f64), threads: usize) -> Option<(f64, f64)> {
    if !evict(paths) {
        println!("(no GNU dd: cold reads skipped)");
        return None;
    }
    let (_, wall, cpu) = timed(read_all);
    rows.row(&format!("read bytes (cold: evicted), {threads} threads"), n, mb, wall, cpu);
    evict(paths);
    let (_, wall_parse, cpu) = timed(parse_all);
    rows.row(&format!("read + parse, template known (cold), {threads} threads"), n, mb, wall_parse, cpu);
    println!("  cold read + parse at {:.0} % of the cold read rate", 100.0 * wall / wall_parse);
    Some((wall, wall_parse))
}

/// A whole build of the folder `dir` (scan, parse — statics once, kept from the stabilisation
/// pass for the write pass —, stabilise, fit the frames' blendweights, write the dataset file) on
/// 1 thread, then N; returns the two walls.
fn build_rows(rows: &mut Rows, dir: &Path, (n, mb): (usize, f64), threads: usize) -> Vec<f64> {
    // Beside the folder, not in it: sdfm refuses to write inside its input.
    let out_dir = tempfile::tempdir().unwrap();
    let out = out_dir.path().join("bench.sdfmdata");
    let mut walls = Vec::new();
    for t in [1, threads] {
        let (report, wall, cpu) = on_threads(t, || timed(|| build_folder(dir, &out, &FolderImport::default(), &BuildOptions::default(), &crate::progress::Silent).unwrap()));
        assert_eq!(report.samples, n);
        rows.row(&format!("dataset build (warm cache), {t} thread{}", if t == 1 { "" } else { "s" }), n, mb, wall, cpu);
        walls.push(wall);
        if t == threads {
            let size = std::fs::metadata(&out).unwrap().len() as f64 / 1e6;
            println!("  {} subjects, {} samples ({} frames), {size:.0} MB written", report.subjects, report.samples, report.frames);
        }
        std::fs::remove_file(&out).unwrap();
    }
    println!("  dataset build: {threads} threads / 1 thread speed-up {:.2}x", walls[0] / walls[1]);
    walls
}

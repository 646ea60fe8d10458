//! Benchmark (not a test): parsing 49k-vertex OBJs (quads with UVs, as face scans are written),
//! serial and in parallel, against reading the same bytes. Prints shapes/s and MB/s.
//!
//!     cargo run --release -p sdfm --example bench_obj_parse [-- SHAPES]

use rayon::prelude::*;
use sdfm::io::obj::{parse_obj, read_obj, write_obj_to};
use sdfm::mesh::Mesh;
use std::time::Instant;

fn main() {
    let shapes: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(48);
    let (nx, ny) = (222, 221); // 49,062 vertices
    let mut m = Mesh::default();
    for y in 0..ny {
        for x in 0..nx {
            let (u, v) = (x as f32 / (nx - 1) as f32, y as f32 / (ny - 1) as f32);
            m.positions.push([u * 180.0 - 90.0, v * 240.0 - 120.0, 40.0 * ((u * 3.1).sin() * (v * 2.3).cos())]);
            m.uvs.push([u, v]);
        }
    }
    let mut text = Vec::new();
    write_obj_to(&mut text, &m).unwrap();
    for y in 0..ny - 1 {
        for x in 0..nx - 1 {
            let i = y * nx + x + 1;
            let (a, b, c, d) = (i, i + 1, i + 1 + nx, i + nx);
            text.extend(format!("f {a}/{a} {b}/{b} {c}/{c} {d}/{d}\n").as_bytes());
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let paths: Vec<_> = (0..shapes).map(|k| dir.path().join(format!("shape_{k}.obj"))).collect();
    for p in &paths {
        std::fs::write(p, &text).unwrap();
    }
    let mb = (text.len() * shapes) as f64 / 1e6;
    println!("{shapes} OBJs of {} vertices, {:.1} MB each, {:.0} MB in all; {} threads", m.positions.len(), text.len() as f64 / 1e6, mb, rayon::current_num_threads());

    let t = Instant::now();
    let bytes: usize = paths.par_iter().map(|p| std::fs::read(p).unwrap().len()).sum();
    let read = t.elapsed().as_secs_f64();
    assert_eq!(bytes, text.len() * shapes);
    let t = Instant::now();
    for p in &paths {
        let mesh = read_obj(p).unwrap();
        assert_eq!(mesh.positions.len(), m.positions.len());
    }
    let serial = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let n: usize = paths.par_iter().map(|p| read_obj(p).unwrap().triangles.len()).sum();
    let parallel = t.elapsed().as_secs_f64();
    assert_eq!(n, shapes * (nx - 1) * (ny - 1) * 2);
    let t = Instant::now();
    for _ in 0..4 {
        parse_obj(&text, std::path::Path::new("mem.obj")).unwrap();
    }
    let in_memory = t.elapsed().as_secs_f64() / 4.0;
    let row = |what: &str, secs: f64| println!("{what:<28} {:>8.1} shapes/s {:>8.0} MB/s", shapes as f64 / secs, mb / secs);
    row("read bytes (page cache)", read);
    row("parse, 1 thread", serial);
    row("parse, all threads", parallel);
    println!("{:<28} {:>8.1} shapes/s {:>8.0} MB/s", "parse from memory, 1 thread", 1.0 / in_memory, text.len() as f64 / 1e6 / in_memory);
    println!("parallel / serial speed-up: {:.2}x; parse / read time: {:.1}x", serial / parallel, parallel / read);
}

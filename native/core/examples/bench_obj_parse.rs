//! Benchmark (not a test): parsing 49k-vertex OBJs and PLYs and a whole `dataset build`
//! (`sdfm::bench::obj_parse`, where the measuring code and its notes live).
//!
//!     cargo run --release -p sdfm --example bench_obj_parse [-- SHAPES] [--json]
//!     bench_obj_parse --write-samples DIR
//!     valgrind --tool=cachegrind bench_obj_parse --parse DIR/bench_1.obj [--known DIR/bench_0.obj] 0|1

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    sdfm::bench::obj_parse::run(&args);
}

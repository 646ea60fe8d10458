#!/usr/bin/env bash
# Every benchmark of issue 11 in one run, then docs/benchmarks.md (scripts/bench/report.py):
# decode vs a PyTorch reference and the bandwidth floor, slider → mesh in Blender vs shape keys,
# training vs PyTorch, paper-scale training, super-resolution, data synthesis and import, and
# the whole-file checksum's cost on opening a 1 GB dataset.
#   bash scripts/bench.sh                 everything (paper scale: ~7.5 GB dataset, deleted after)
#   bash scripts/bench.sh --no-paper      everything but the paper-scale training
#   bash scripts/bench.sh --only NAME...  some sections (decode blender train texture data paper checksum)
# Results land in out/bench/ (one .out/.err/.cmd/.load per measurement). The machine may be shared:
# compare the ratios, each measured within one run; the load average is recorded per section.
set -euo pipefail
# Lower priority for everything below: the machine is shared.
[ -n "${BENCH_NICED:-}" ] || BENCH_NICED=1 exec nice -n 10 "$0" "$@"
cd "$(dirname "$0")/.."
ROOT=$PWD
# shellcheck disable=SC1091
. .venv/bin/activate
unset LD_LIBRARY_PATH
OUT=${BENCH_OUT:-$ROOT/out/bench}
SCRATCH=${BENCH_SCRATCH:-$OUT/scratch}
SECTIONS="decode blender train texture data paper checksum"
ONLY=""
case "${1:-}" in
  --no-paper) SECTIONS="decode blender train texture data checksum" ;;
  --only) shift; for s in "$@"; do
            [[ " $SECTIONS " == *" $s "* ]] || { echo "$0: unknown section '$s' (sections: $SECTIONS)" >&2; exit 2; }
          done
          SECTIONS="$*"; ONLY=$SECTIONS ;;
  "") ;;
  *) echo "usage: $0 [--no-paper | --only SECTION...]" >&2; exit 2 ;;
esac
mkdir -p "$OUT" "$SCRATCH"
SDFM=$ROOT/target/release/sdfm
TR=scripts/bench/torch_reference.py

# run NAME CMD...: stdout/stderr/command/load/wall seconds of one measurement under $OUT.
run() {
  local name=$1; shift
  echo "== $name: $*" >&2
  printf '%s\n' "$*" > "$OUT/$name.cmd"
  cut -d' ' -f1-3 /proc/loadavg > "$OUT/$name.load"
  local t0; t0=$(date +%s.%N)
  "$@" > "$OUT/$name.out" 2> "$OUT/$name.err" || { echo "$name failed: see $OUT/$name.err" >&2; tail -5 "$OUT/$name.err" >&2; }
  echo "$(date +%s.%N) - $t0" | bc > "$OUT/$name.wall"
  cut -d' ' -f1-3 /proc/loadavg >> "$OUT/$name.load"
}
want() { [[ " $SECTIONS " == *" $1 "* ]]; }

python scripts/bench/report.py machine > "$OUT/machine.json"

if want decode || want blender; then
  for grid in 100 222; do
    [ -f "$SCRATCH/m$grid.sdfm" ] || python scripts/bench/models.py "$SCRATCH/m$grid.sdfm" "$grid" >&2
  done
fi
if want decode; then
  run decode_10k python $TR decode "$SCRATCH/m100.sdfm" --frames 1,1000 --json
  run decode_49k python $TR decode "$SCRATCH/m222.sdfm" --frames 1,1000 --json
  run decode_rust_49k "$SDFM" model bench --vertices 49284 --expressions 24 --widths 128 --json
fi
if want blender; then
  run blender_49k python scripts/bench/addon_update.py --model "$SCRATCH/m222.sdfm" --updates 60 --json
fi
if want train; then
  [ -f "$SCRATCH/train/dataset.sdfmdata" ] || "$SDFM" synth --subjects 8 --vertices 10000 --texture-size 0 --dynamic-subjects 0 --out "$SCRATCH/train" --json > /dev/null
  run train_10k python $TR train "$SCRATCH/train/dataset.sdfmdata" --batch-size 32 --steps 12 --json
fi
if want texture; then
  run texture_1024 /usr/bin/time -v "$SDFM" bench-texture --size 1024 --reps 3
fi
if want data; then
  rm -rf "$SCRATCH/synth" "$SCRATCH/folders" "$SCRATCH/import.sdfmdata"
  run synth_50x10k /usr/bin/time -v "$SDFM" synth --subjects 50 --vertices 10000 --texture-size 256 --dynamic-subjects 0 --out "$SCRATCH/synth" --json
  run synth_8x10k_dyn /usr/bin/time -v "$SDFM" synth --subjects 8 --vertices 10000 --texture-size 0 --dynamic-subjects 2 --frames 200 --out "$SCRATCH/synth_dyn" --json
  "$SDFM" dataset export "$SCRATCH/synth_dyn/dataset.sdfmdata" --out "$SCRATCH/folders" > /dev/null
  run import_8x10k_dyn /usr/bin/time -v "$SDFM" dataset build "$SCRATCH/folders" --out "$SCRATCH/import.sdfmdata"
  # OBJ parsing at 49k vertices vs reading the same bytes, 1 and N threads, and a whole build.
  cargo build --release --locked -p sdfm --example bench_obj_parse >&2
  run obj_parse_49k "$ROOT/target/release/examples/bench_obj_parse" 48 --json
  rm -rf "$SCRATCH/synth" "$SCRATCH/synth_dyn" "$SCRATCH/folders" "$SCRATCH/import.sdfmdata"
fi
if want checksum; then
  # The whole-file checksum's cost on opening a ~1 GB dataset, against the plain read (same run).
  [ -f "$SCRATCH/checksum/dataset.sdfmdata" ] || "$SDFM" synth --subjects 36 --vertices 49000 --texture-size 0 --dynamic-subjects 0 --out "$SCRATCH/checksum" > /dev/null
  cargo build --release --locked -p sdfm --example bench_checksum >&2
  run checksum_1g "$ROOT/target/release/examples/bench_checksum" "$SCRATCH/checksum/dataset.sdfmdata" --rounds 7 --json
  rm -rf "$SCRATCH/checksum"
fi
if want paper; then
  PAPER=$SCRATCH/paper
  # ~15 GB: kept only while training is measured (BENCH_KEEP_PAPER=1 keeps it for a rerun).
  [ -f "$PAPER/dataset.sdfmdata" ] || run paper_synth /usr/bin/time -v "$SDFM" synth --subjects 224 --vertices 49000 --texture-size 0 --dynamic-subjects 17 --frames 430 --out "$PAPER" --json
  run paper_train /usr/bin/time -v python scripts/bench/train_steps.py "$PAPER/dataset.sdfmdata" --steps 40 --batch-size 32
  [ -n "${BENCH_KEEP_PAPER:-}" ] || rm -rf "$PAPER"
fi
# --only rewrites just its sections of the existing document; the rest stays as last measured.
# Written to a temporary name and renamed, so a failed report leaves the old document whole.
# shellcheck disable=SC2086
python scripts/bench/report.py markdown "$OUT" docs/benchmarks.md $ONLY > docs/benchmarks.md.tmp
mv docs/benchmarks.md.tmp docs/benchmarks.md
echo "wrote docs/benchmarks.md${ONLY:+ (sections: $ONLY)}" >&2

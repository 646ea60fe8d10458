#!/usr/bin/env bash
# Benchmark (not a test) of `sdfm synth`: the headline run (50 subjects × 24 shapes, ~10k vertices,
# 256² textures) and how time grows with vertices and texture size. Prints wall and CPU seconds;
# compare ratios within one run (the machine may be shared).
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=target/release/sdfm
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
unset LD_LIBRARY_PATH
run() {
    local label=$1; shift
    local t
    t=$( { /usr/bin/time -f "%e %U %S" "$BIN" synth --dynamic-subjects 0 --out "$OUT/d" --json "$@" > "$OUT/summary.json"; } 2>&1 | tail -1)
    read -r wall user sys <<< "$t"
    local mb
    mb=$(python3 -c "import json;print(round(json.load(open('$OUT/summary.json'))['bytes']/1e6))")
    printf "%-34s wall %6.2f s  cpu %6.2f s  file %5s MB\n" "$label" "$wall" "$(echo "$user + $sys" | bc)" "$mb"
    rm -rf "$OUT/d"
}
echo "cores: $(nproc), load: $(cut -d' ' -f1-3 /proc/loadavg)"
run "50 subj, 10k verts, 256² tex" --subjects 50 --vertices 10000 --texture-size 256
run "50 subj, 10k verts, no tex" --subjects 50 --vertices 10000 --texture-size 0
for v in 5000 10000 20000 49000; do
    run "20 subj, ${v} verts, no tex" --subjects 20 --vertices "$v" --texture-size 0
done
for t in 128 256 512 1024; do
    run "10 subj, 10k verts, ${t}² tex" --subjects 10 --vertices 10000 --texture-size "$t"
done

#!/usr/bin/env bash
# Long fuzzing run: every proptest fuzzer of sdfm's file readers with large case counts (the
# normal test run keeps them small). Each case is one hostile file; a panic, an error that does
# not name the file, or a failed build that leaves a dataset file fails the run.
#   bash scripts/fuzz.sh          ~10-15 min on 2 busy cores (niced)
#   bash scripts/fuzz.sh 10       10 % of the default case counts (a quick check)
#   bash scripts/fuzz.sh 10 image only the fuzzers whose name contains "image"
# Why not cargo-fuzz: it needs nightly and an instrumented rebuild of the whole crate, which links
# libtorch (a second multi-GB target folder); proptest's structured mutations run on stable.
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck disable=SC1091
. .venv/bin/activate
export LIBTORCH_USE_PYTORCH=1 OMP_NUM_THREADS=1
PERCENT=${1:-100}
ONLY=${2:-}

# test name (in the sdfm library, or INTEGRATION:<test file>)   cases at 100 %   file class
FUZZERS=(
  "io::obj::tests::random_bytes_never_panic                          1000000 OBJ"
  "io::obj::tests::random_obj_like_text_never_panics                 1000000 OBJ"
  "io::obj::tests::digits8_matches_a_byte_loop                       1000000 OBJ"
  "io::obj::tests::fast_float_matches_std_on_shortest_f32_text       1000000 OBJ"
  "io::obj::tests::plain_decimals_match_the_general_fast_path        1000000 OBJ"
  "io::obj::tests::known_faces_never_change_the_result               200000 OBJ"
  "io::ply::tests::random_bytes_never_panic                          1000000 PLY"
  "io::ply::tests::corrupted_headers_and_bodies_never_panic          1000000 PLY"
  "io::image_fuzz_tests::mutated_png_and_exr_files_never_panic       150000 PNG/EXR"
  "io::image_fuzz_tests::random_bytes_as_png_and_exr                 200000 PNG/EXR"
  "dataset::manifest_fuzz_tests::mutated_toml_and_json_manifests_never_panic 20000 manifest"
  "INTEGRATION:fuzz_dataset_file                                     60000 dataset"
  "model::fuzz_tests::byte_flips_of_a_valid_model                    6000 model"
  "model::fuzz_tests::truncations_of_a_valid_model                   6000 model"
)

echo "building the tests"
nice -n 10 cargo test --release -p sdfm --no-run 2>&1 | tail -1

total=0
start=$SECONDS
printf '%-72s %9s %7s  %s\n' fuzzer cases seconds result
for line in "${FUZZERS[@]}"; do
  read -r name cases class <<<"$line"
  [[ -n $ONLY && $name != *$ONLY* ]] && continue
  cases=$((cases * PERCENT / 100))
  [ "$cases" -lt 1 ] && cases=1
  t0=$SECONDS
  if [[ $name == INTEGRATION:* ]]; then
    file=${name#INTEGRATION:}
    # Three fuzzers in that file (random bytes, byte flips, truncations) plus one fixed case.
    cmd=(cargo test --release -p sdfm --test "$file" -- --test-threads=1)
    inputs=$((cases * 3 + 1))
  else
    cmd=(cargo test --release -p sdfm --lib -- --exact "$name" --test-threads=1)
    inputs=$cases
  fi
  if PROPTEST_CASES=$cases nice -n 10 "${cmd[@]}" >/tmp/sdfm-fuzz.log 2>&1; then
    result=ok
  else
    result=FAILED
    tail -40 /tmp/sdfm-fuzz.log
  fi
  printf '%-72s %9d %7d  %s (%s)\n' "$name" "$inputs" $((SECONDS - t0)) "$result" "$class"
  total=$((total + inputs))
  if [ "$result" != ok ]; then
    echo "fuzzing found a failure (log above)"
    exit 1
  fi
done
echo "total: $total hostile inputs in $((SECONDS - start)) s, 0 panics, every rejection named its file"

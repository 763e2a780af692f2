#!/usr/bin/env bash
# The CPU renderer against a plain scalar z-buffer in C (gcc -O3 -march=native, OpenMP,
# two threads) on the reference case at 64, 128 and 256 pixels, N = 200: hypotheses per
# second of each and their ratio. Needs gcc with OpenMP. Not part of the tests: a speed
# figure for the README (issue 15, item 4).
set -euo pipefail
cd "$(dirname "$0")/.."
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
gcc -O3 -march=native -fopenmp benches/c_reference/zbuffer.c -o "$work/zbuffer" -lm
cargo build --release --quiet --example reference_case
bin="${CARGO_TARGET_DIR:-target}/release/examples/reference_case"
for crop in 64 128 256; do
    ours="$("$bin" "$crop" 200 "$work/case.txt")"
    theirs="$(OMP_NUM_THREADS=2 "$work/zbuffer" "$work/case.txt" 2)"
    echo "$ours"
    echo "$theirs"
    rate() { sed -E 's/.*: ([0-9]+) hypotheses\/s.*/\1/' <<<"$1"; }
    awk -v a="$(rate "$ours")" -v b="$(rate "$theirs")" \
        'BEGIN { printf "ratio at this crop: %.2f\n", a / b }'
done

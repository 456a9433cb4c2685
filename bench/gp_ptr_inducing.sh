#!/usr/bin/env bash
# Inducing-point GP-PTR: fit time and peak memory against N and M, and agreement with dense
# GP-PTR at N = 2000 (docs/PERFORMANCE.md, "Inducing-point GP-PTR").
#
#   bench/gp_ptr_inducing.sh OUTDIR
#
# Needs a release build (cargo build --release -p ptrank-cli). Single-threaded; run nothing else.
set -euo pipefail
out=${1:?usage: $0 OUTDIR}
here=$(cd "$(dirname "$0")" && pwd)
ptrank=${PTRANK:-$here/../target/release/ptrank}
[ -x "$ptrank" ] || { echo "$ptrank: not built; run cargo build --release -p ptrank-cli" >&2; exit 1; }
mkdir -p "$out"
"$ptrank" bench gp-ptr-inducing --n 2000 --inducing 256 --compare-dense --out "$out/agree-2000"
for n in 1000 10000 100000; do
  for m in 128 256 512; do
    "$ptrank" bench gp-ptr-inducing --n "$n" --inducing "$m" --out "$out/n$n-m$m"
  done
done

#!/usr/bin/env bash
# GP-PTR fit time, peak memory and agreement: ptrank against PyMC's ADVI on identical inputs.
# The numbers behind docs/PERFORMANCE.md, "GP-PTR vs PyMC".
#
#   bench/gp_ptr_vs_pymc.sh OUTDIR [N ...]        (default N: 100 250 500 1000 2000)
#
# For each N it
#   1. fits GP-PTR with ptrank's defaults (`ptrank bench gp-ptr`; it writes the inputs),
#   2. fits the same model on the same states and comparisons with PyMC's defaults
#      (adagrad-window, learning rate 1e-3, 10 000 iterations) — in full up to FULL_MAX states,
#      above that timed over TIME_ITERS iterations and extrapolated to 10 000,
#   3. fits a converged PyMC reference (learning rate REF_LR for REF_ITERS iterations) up to
#      REF_MAX states,
#   4. prints one markdown table row (`ptrank bench compare`).
# With REPEATS=k (default 1) steps 1 and 2 run k times each, alternating, and the row uses the run
# of median fit time on each side: wall times on a shared VM vary by ±20 % from run to run.
# PAIRS_PER_STATE=k (default 5) sets the comparisons per state (`ptrank bench gp-ptr --pairs-per-state`).
# With PTRANK_BEFORE=/path/to/another/ptrank that binary is timed too, in the same loop, and gets
# a second row against the same PyMC runs (before/after a change, side by side).
#
# Needs a release build (cargo build --release -p ptrank-cli) and a scratch virtual environment
# with PyMC, outside the repository, whose interpreter is $PYMC_PYTHON:
#   apt-get install libopenblas-dev
#   python3 -m venv /work/venv-pymc && /work/venv-pymc/bin/pip install pymc
# PyMC gets OpenBLAS on one thread, its fastest setting on this machine; ptrank is single-threaded.
# Run nothing else meanwhile: both sides are timed by wall clock.
set -euo pipefail

out=${1:?usage: $0 OUTDIR [N ...]}
shift
if [ $# -gt 0 ]; then ns=("$@"); else ns=(100 250 500 1000 2000); fi
py=${PYMC_PYTHON:-/work/venv-pymc/bin/python}
full_max=${FULL_MAX:-500}
time_iters=${TIME_ITERS:-200}
ref_max=${REF_MAX:-500}
ref_lr=${REF_LR:-0.01}
ref_iters=${REF_ITERS:-20000}
repeats=${REPEATS:-1}
pps=${PAIRS_PER_STATE:-5}
before=${PTRANK_BEFORE:-}
here=$(cd "$(dirname "$0")" && pwd)
ptrank=${PTRANK:-$here/../target/release/ptrank}
[ -x "$ptrank" ] || { echo "$ptrank: not built; run cargo build --release -p ptrank-cli" >&2; exit 1; }
"$py" -c "import pymc" 2>/dev/null || { echo "$py: no pymc; see the header of $0" >&2; exit 1; }
export PYTENSOR_FLAGS=blas__ldflags=-lopenblas OPENBLAS_NUM_THREADS=1

mkdir -p "$out"
echo "| N | comparisons | ptrank fit | ptrank peak RSS | PyMC 10 000 it | PyMC peak RSS | speed-up | ρ vs PyMC | ρ vs PyMC converged |"
echo "|---|---|---|---|---|---|---|---|---|"
for n in "${ns[@]}"; do
  d=$out/$n
  pymc_args=(--states "$d/ptrank.1/states.csv" --pairs "$d/ptrank.1/pairs.csv" --seed 0)
  for k in $(seq "$repeats"); do
    "$ptrank" bench gp-ptr --n "$n" --pairs-per-state "$pps" --out "$d/ptrank.$k" > "$d.ptrank.$k.log"
    if [ -n "$before" ]; then
      "$before" bench gp-ptr --n "$n" --pairs-per-state "$pps" --out "$d/before.$k" > "$d.before.$k.log"
    fi
    if [ "$n" -le "$full_max" ]; then
      "$py" "$here/pymc_gp_ptr.py" "${pymc_args[@]}" --iters 10000 --out "$d/pymc.$k" > "$d.pymc.$k.log" 2>&1
    else
      "$py" "$here/pymc_gp_ptr.py" "${pymc_args[@]}" --time-iters "$time_iters" --draws 0 --out "$d/pymc.$k" \
        > "$d.pymc.$k.log" 2>&1
    fi
  done
  # The run of median fit time on each side, as $d/ptrank and $d/pymc.
  sides=(ptrank pymc)
  [ -z "$before" ] || sides+=(before)
  for side in "${sides[@]}"; do
    median=$(python3 -c 'import json,sys; r=sorted(sys.argv[1:], key=lambda d: json.load(open(d+"/timing.json"))["fit_s"]); print(r[len(r)//2])' "$d/$side".*)
    rm -rf "${d:?}/$side" && cp -r "$median" "$d/$side"
  done
  ref=()
  if [ "$n" -le "$ref_max" ]; then
    "$py" "$here/pymc_gp_ptr.py" "${pymc_args[@]}" --iters "$ref_iters" --learning-rate "$ref_lr" --draws 0 \
      --out "$d/pymc-ref" > "$d.pymc-ref.log" 2>&1
    ref=(--reference "$d/pymc-ref")
  fi
  "$ptrank" bench compare --ours "$d/ptrank" --pymc "$d/pymc" "${ref[@]}"
  if [ -n "$before" ]; then
    echo "$("$ptrank" bench compare --ours "$d/before" --pymc "$d/pymc" "${ref[@]}") (PTRANK_BEFORE)"
  fi
done

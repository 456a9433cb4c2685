#!/usr/bin/env bash
# BO-UCB scanning step: ptrank against scikit-learn on identical poses, one after the other, on
# the same machine with the same thread count. The numbers behind docs/PERFORMANCE.md, "BO-UCB".
#
#   bench/bo_vs_sklearn.sh OUTDIR [ARGS...]     (ARGS go to both sides: --n, --steps, --grid, --repeats)
#
# 1. `ptrank bench bo --out OUTDIR/ptrank` times a step (refit on n poses + UCB argmax over the
#    lattice) at each n and a whole loop, and writes the poses it used (OUTDIR/ptrank/poses.csv);
# 2. bench/sklearn_bo.py does the same work with GaussianProcessRegressor on those poses;
# 3. prints a markdown table with the ratios (scikit-learn time / ptrank time).
#
# Needs a release build (cargo build --release -p ptrank-cli) and a scratch virtual environment
# outside the repository with scikit-learn, whose interpreter is $SKLEARN_PYTHON:
#   python3 -m venv /work/venv-pymc && /work/venv-pymc/bin/pip install scikit-learn
# THREADS (default 1) sets OPENBLAS_NUM_THREADS / OMP_NUM_THREADS / MKL_NUM_THREADS for the
# peer; ptrank's GP is single-threaded. Run nothing else meanwhile: both sides are timed by
# wall clock.
set -euo pipefail

out=${1:?usage: $0 OUTDIR [ARGS...]}
shift
# Only the settings both sides take: ptrank's --seed and --out have no peer counterpart (the peer
# reads ptrank's poses), so they are refused here rather than failing in the peer.
for a in "$@"; do
  case $a in
    --seed|--seed=*|--out|--out=*) echo "$0: $a is not passed to both sides (ARGS: --n, --steps, --grid, --repeats)" >&2; exit 2 ;;
  esac
done
py=${SKLEARN_PYTHON:-/work/venv-pymc/bin/python}
threads=${THREADS:-1}
here=$(cd "$(dirname "$0")" && pwd)
ptrank=${PTRANK:-$here/../target/release/ptrank}
[ -x "$ptrank" ] || { echo "$ptrank: not built; run cargo build --release -p ptrank-cli" >&2; exit 1; }
"$py" -c "import sklearn" 2>/dev/null || { echo "$py: no scikit-learn; see the header of $0" >&2; exit 1; }
export OPENBLAS_NUM_THREADS=$threads OMP_NUM_THREADS=$threads MKL_NUM_THREADS=$threads

# ptrank's folder is its own (it refuses one holding files it did not write); the peer's beside it.
mkdir -p "$out"
"$ptrank" bench bo --out "$out/ptrank" "$@" > "$out/ptrank.jsonl"
"$py" "$here/sklearn_bo.py" --poses "$out/ptrank/poses.csv" "$@" > "$out/sklearn.jsonl"
"$py" - "$out/ptrank.jsonl" "$out/sklearn.jsonl" <<'EOF'
import json, sys
ours = [json.loads(l) for l in open(sys.argv[1])]
peer = [json.loads(l) for l in open(sys.argv[2])]
ms = lambda s: f"{s * 1e3:.1f} ms"
print("| n | ptrank step (fit + predict) | scikit-learn step (fit + predict) | ratio |")
print("|---|---|---|---|")
for o in ours:
    if "n" not in o:
        continue
    p = next(p for p in peer if p.get("n") == o["n"])
    print(f"| {o['n']} | {ms(o['step_s_median'])} ({ms(o['fit_s_median'])} + {ms(o['predict_s_median'])}) "
          f"| {ms(p['step_s_median'])} ({ms(p['fit_s_median'])} + {ms(p['predict_s_median'])}) "
          f"| {p['step_s_median'] / o['step_s_median']:.1f}× |")
lo = next((o for o in ours if "loop_steps" in o), None)
lp = next((p for p in peer if "loop_steps" in p), None)
if lo and lp:
    print(f"| loop of {lo['loop_steps']} steps | {lo['loop_s']:.2f} s ({lo['fit_s']:.2f} + {lo['predict_s']:.2f}) "
          f"| {lp['loop_s']:.2f} s ({lp['fit_s']:.2f} + {lp['predict_s']:.2f}) | {lp['loop_s'] / lo['loop_s']:.1f}× |")
EOF

#!/usr/bin/env bash
# Control tasks: env steps/s and PPO training steps/s, ptrank against gymnasium and
# Stable-Baselines3, one after the other, on the same machine with the same thread count. The
# numbers behind docs/PERFORMANCE.md, "Control tasks".
#
#   bench/control_vs_sb3.sh pendulum|acrobot [THREADS] [PPO_STEPS]
#
# ptrank: `ptrank bench control --env ENV --ppo-steps PPO_STEPS` with RAYON_NUM_THREADS=THREADS;
# the peer: bench/sb3_ppo.py --envs GYM_ID --steps PPO_STEPS --threads THREADS (SB3's PPO
# defaults, VecNormalize on observations). THREADS defaults to 1 (neither side gains from a
# second thread at these net sizes), PPO_STEPS to 20480. Prints a markdown table with the ratios.
#
# Needs a release build and a scratch virtual environment outside the repository, whose
# interpreter is $SB3_PYTHON:
#   python3 -m venv /work/venv-torch
#   /work/venv-torch/bin/pip install torch numpy stable-baselines3 gymnasium==1.4.0
# Run nothing else meanwhile: both sides are timed by wall clock.
set -euo pipefail

env=${1:?usage: $0 pendulum|acrobot [THREADS] [PPO_STEPS]}
case $env in pendulum) gym=Pendulum-v1 ;; acrobot) gym=Acrobot-v1 ;; *) echo "$0: unknown env $env" >&2; exit 2 ;; esac
threads=${2:-1}
steps=${3:-20480}
py=${SB3_PYTHON:-/work/venv-torch/bin/python}
here=$(cd "$(dirname "$0")" && pwd)
ptrank=${PTRANK:-$here/../target/release/ptrank}
[ -x "$ptrank" ] || { echo "$ptrank: not built; run cargo build --release -p ptrank-cli" >&2; exit 1; }
"$py" -c "import stable_baselines3" 2>/dev/null || { echo "$py: no stable_baselines3; see the header of $0" >&2; exit 1; }

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
RAYON_NUM_THREADS=$threads "$ptrank" bench control --env "$env" --ppo-steps "$steps" > "$tmp/ours.jsonl"
OMP_WAIT_POLICY=PASSIVE "$py" "$here/sb3_ppo.py" --envs "$gym" --steps "$steps" --threads "$threads" > "$tmp/peer.json"
"$py" - "$tmp/ours.jsonl" "$tmp/peer.json" "$gym" "$threads" <<'PY'
import json, sys
ours = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
peer = json.load(open(sys.argv[2]))
gym, threads = sys.argv[3], sys.argv[4]
env_o = next(o for o in ours if o["mode"] == "env" and o["env"] == gym)
ppo_o = next(o for o in ours if o["mode"] == "ppo")
env_p = next(p for p in peer["raw_env"] if p["env"] == gym)
ppo_p = next(p for p in peer["ppo"] if p["env"] == gym)
print("| | ptrank | gymnasium / SB3 | ratio |")
print("|---|---|---|---|")
print(f"| {gym} env steps/s | {env_o['steps_per_s']:,.0f} | {env_p['steps_per_s']:,.0f} | {env_o['steps_per_s'] / env_p['steps_per_s']:.0f}× |")
print(f"| PPO on {gym}, steps/s, {threads} thread(s) | {ppo_o['steps_per_s']:,.0f} ({ppo_o['seconds']:.1f} s) "
      f"| {ppo_p['steps_per_s']:,.0f} ({ppo_p['wall_s']:.1f} s) | {ppo_o['steps_per_s'] / ppo_p['steps_per_s']:.1f}× |")
PY

#!/usr/bin/env python3
"""BO-UCB step time with scikit-learn: the peer of `ptrank bench bo` (docs/PERFORMANCE.md).

The scanning policy's per-frame work: refit a 3-D GP with a bounded maximum-likelihood length
scale on the n poses observed so far, predict mean and std on a lattice of candidate poses over
the 50 x 50 x 30 mm volume, move to the argmax of mu + sigma. The GP is the paper's
`GaussianProcessRegressor(RBF(length_scale=0.005, length_scale_bounds=(1e-5, 0.01)), alpha=0.5)`
(scikit-learn defaults otherwise: one L-BFGS-B start, no restarts, no target normalisation).

    python bench/sklearn_bo.py --poses DIR/poses.csv [--n 25,50,100,200,350] [--repeats 5]
                               [--steps 350] [--grid 21,21,13]

`poses.csv` is written by `ptrank bench bo --out DIR` (columns x, y, z, reward), so both sides
fit identical data. Prints one JSON line per n (`n`, `step_s_median`, `fit_s_median`,
`predict_s_median`, seconds) and one for the whole loop (`loop_steps`, `loop_s`, `fit_s`,
`predict_s`), in the format of `ptrank bench bo`. Run it in a scratch virtual environment
outside the repository (pip install scikit-learn numpy); set OPENBLAS_NUM_THREADS /
OMP_NUM_THREADS to the thread count ptrank runs with (bench/bo_vs_sklearn.sh does).
"""

import argparse
import json
import statistics
import time
import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF

LOWER = np.array([0.0, 0.0, 0.0])
UPPER = np.array([0.05, 0.05, 0.03])
# The synthetic reward of the loop: a bump at TARGET (metres) of width WIDTH; the same function
# as ptrank's `bench bo`.
TARGET = np.array([0.03, 0.02, 0.015])
WIDTH = 0.008
INITIAL_RANDOM = 5


def reward(pose):
    return float(np.exp(-np.sum((pose - TARGET) ** 2) / (2 * WIDTH**2)))


def lattice(grid):
    axes = [np.linspace(LOWER[d], UPPER[d], grid[d]) if grid[d] > 1 else np.array([0.5 * (LOWER[d] + UPPER[d])])
            for d in range(3)]
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)


def step(x, y, candidates):
    """One policy step: fit, predict, argmax. Returns (pose, fit seconds, predict seconds)."""
    t0 = time.perf_counter()
    gp = GaussianProcessRegressor(RBF(length_scale=0.005, length_scale_bounds=(1e-5, 0.01)), alpha=0.5)
    gp.fit(x, y)
    t1 = time.perf_counter()
    mean, std = gp.predict(candidates, return_std=True)
    pose = candidates[int(np.argmax(mean + std))]
    t2 = time.perf_counter()
    return pose, t1 - t0, t2 - t1


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--poses", required=True, help="poses.csv from `ptrank bench bo --out DIR`")
    ap.add_argument("--n", default="25,50,100,200,350", help="observation counts, comma-separated")
    ap.add_argument("--repeats", type=int, default=5, help="timed steps per n (median reported)")
    ap.add_argument("--steps", type=int, default=350, help="steps of the whole loop (0: skip it)")
    ap.add_argument("--grid", default="21,21,13", help="candidate lattice, points per axis")
    a = ap.parse_args()
    data = np.loadtxt(a.poses, delimiter=",", skiprows=1, ndmin=2)
    grid = [int(g) for g in a.grid.split(",")]
    if len(grid) != 3 or min(grid) < 1:
        ap.error(f"--grid {a.grid}: need three positive counts")
    candidates = lattice(grid)
    # The length scale sits at its bound for much of the loop; scikit-learn warns each time.
    warnings.filterwarnings("ignore", category=ConvergenceWarning)
    for n in [int(v) for v in a.n.split(",")]:
        if not 1 <= n <= len(data):
            ap.error(f"--n {n}: {a.poses} has {len(data)} poses")
        x, y = data[:n, :3], data[:n, 3]
        fits, preds = [], []
        for _ in range(a.repeats):
            _, f, p = step(x, y, candidates)
            fits.append(f)
            preds.append(p)
        print(json.dumps({
            "peer": "scikit-learn", "mode": "bo", "n": n, "candidates": len(candidates),
            "step_s_median": statistics.median(f + p for f, p in zip(fits, preds)),
            "fit_s_median": statistics.median(fits), "predict_s_median": statistics.median(preds),
        }), flush=True)
    if a.steps > 0:
        x = data[:INITIAL_RANDOM, :3].copy()
        y = np.array([reward(p) for p in x])
        fit_s = pred_s = 0.0
        t0 = time.perf_counter()
        while len(x) < a.steps:
            pose, f, p = step(x, y, candidates)
            fit_s += f
            pred_s += p
            x = np.vstack([x, pose])
            y = np.append(y, reward(pose))
        print(json.dumps({
            "peer": "scikit-learn", "mode": "bo", "loop_steps": a.steps, "candidates": len(candidates),
            "loop_s": time.perf_counter() - t0, "fit_s": fit_s, "predict_s": pred_s,
            "best_reward": float(y.max()),
        }), flush=True)


if __name__ == "__main__":
    main()

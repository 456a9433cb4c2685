#!/usr/bin/env python3
"""PyMC ADVI reference fit of the probabilistic-temporal-ranking GP model.

Side-by-side benchmark for the Rust implementation: same inputs, same model.

Model (PyMC 5 API, unit-amplitude Matern-3/2 kernel):
    ls    ~ Gamma(alpha=2.0, beta=0.5)
    noise ~ HalfCauchy(beta=1.0, shape=N)          # per-state variances (diagonal)
    K     = Matern32(d, ls=ls)(X) + diag(noise)
    r     ~ MvNormal(0, cov=K)
    g     ~ Bernoulli(p=sigmoid(r[j] - r[i]))      # g = 1 <=> state j preferred

Fit: pm.fit(n=iters, method="advi", random_seed=seed) with PyMC defaults
(obj_optimizer = adagrad_window(learning_rate=1e-3, n_win=10), 1 MC sample);
--learning-rate changes only the adagrad-window step.

Run with OpenBLAS, single threaded:
    PYTENSOR_FLAGS=blas__ldflags=-lopenblas OPENBLAS_NUM_THREADS=1 \
        /work/venv-pymc/bin/python bench/pymc_gp_ptr.py \
        --states states.csv --pairs pairs.csv --iters 10000 --seed 0 --out DIR

Timing (all wall clock, time.perf_counter):
    build_s   : building the PyMC model graph.
    compile_s : from entering pm.fit until the first optimiser step has returned,
                i.e. ADVI construction + pytensor compilation of the step function
                + exactly one iteration.
    fit_s     : the remaining (iterations - 1) optimiser steps.
    s_per_iter: fit_s / (iterations - 1).
The timing is taken with a pm.fit callback (called after every step); the
progress bar is off by default (--progressbar turns it on) so that its per-step
overhead does not pollute s_per_iter.

Posterior means: r is unconstrained, so its variational (mean-field Gaussian)
mean is exact and is what rewards.csv holds. ls is log-transformed, so the
exact q-mean is exp(mu + sigma^2 / 2) (log-normal); a --draws Monte-Carlo mean
is reported next to it.
"""
import argparse
import csv
import json
import os
import resource
import sys
import time

import numpy as np


def read_states(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], [r for r in rows[1:] if r]
    X = np.asarray([[float(v) for v in r] for r in body], dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != len(header):
        raise SystemExit(f"{path}: expected {len(header)} columns per row")
    return X


def read_pairs(path):
    with open(path, newline="") as f:
        rd = csv.DictReader(f)
        cols = {c.strip(): c for c in rd.fieldnames}
        for c in ("i", "j", "g"):
            if c not in cols:
                raise SystemExit(f"{path}: missing column {c!r} (have {rd.fieldnames})")
        ii, jj, gg = [], [], []
        for row in rd:
            ii.append(int(row[cols["i"]]))
            jj.append(int(row[cols["j"]]))
            gg.append(int(float(row[cols["g"]])))
    return (np.asarray(ii, dtype=np.int64), np.asarray(jj, dtype=np.int64),
            np.asarray(gg, dtype=np.int64))


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--states", required=True)
    ap.add_argument("--pairs", required=True)
    ap.add_argument("--iters", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--draws", type=int, default=1000,
                    help="draws from q for the Monte-Carlo check of the means (0 = skip)")
    ap.add_argument("--time-iters", type=int, default=None,
                    help="run only K iterations (timing / extrapolation mode)")
    ap.add_argument("--learning-rate", type=float, default=1e-3,
                    help="adagrad-window learning rate (PyMC's default 1e-3); a larger one with "
                         "more --iters gives a converged reference posterior")
    ap.add_argument("--progressbar", action="store_true")
    args = ap.parse_args()

    X = read_states(args.states)
    I, J, G = read_pairs(args.pairs)
    N, d = X.shape
    P = len(G)
    if P == 0:
        raise SystemExit("no pairs")
    if I.min() < 0 or J.min() < 0 or max(I.max(), J.max()) >= N:
        raise SystemExit("pair index out of range")
    if not np.isin(G, (0, 1)).all():
        raise SystemExit("g must be 0 or 1")
    n_iter = args.time_iters if args.time_iters is not None else args.iters
    if n_iter < 2:
        raise SystemExit("need at least 2 iterations")

    import pytensor
    import pytensor.tensor as pt
    import pymc as pm

    blas = pytensor.config.blas__ldflags
    if not blas:
        print("WARNING: pytensor.config.blas__ldflags is empty -> no BLAS; "
              "set PYTENSOR_FLAGS=blas__ldflags=-lopenblas", file=sys.stderr)

    t_build0 = time.perf_counter()
    with pm.Model() as model:
        ls = pm.Gamma("ls", alpha=2.0, beta=0.5)
        noise = pm.HalfCauchy("noise", beta=1.0, shape=N)
        K = pm.gp.cov.Matern32(d, ls=ls)(X) + pt.diag(noise)
        r = pm.MvNormal("r", mu=np.zeros(N), cov=K, shape=N)
        pm.Bernoulli("g", p=pm.math.sigmoid(r[J] - r[I]), observed=G)
    build_s = time.perf_counter() - t_build0

    stamps = {}

    def timer(approx, losses, i):
        # called after step i (1-based)
        if i == 1:
            stamps["first"] = time.perf_counter()

    with model:
        t0 = time.perf_counter()
        approx = pm.fit(n=n_iter, method="advi", random_seed=args.seed,
                        obj_optimizer=pm.adagrad_window(learning_rate=args.learning_rate),
                        callbacks=[timer], progressbar=args.progressbar)
        t_end = time.perf_counter()
    compile_s = stamps["first"] - t0
    fit_s = t_end - stamps["first"]
    s_per_iter = fit_s / (n_iter - 1)

    # exact variational means / sds, unpacked per value variable
    grp = approx.groups[0]
    mu_flat = np.asarray(approx.mean.eval())
    sd_flat = np.asarray(approx.std.eval())
    q = {}
    for name, slc, shape, _dtype in grp.ordering.values():
        q[name] = (mu_flat[slc].reshape(shape), sd_flat[slc].reshape(shape))
    r_mean = q["r"][0].reshape(N)
    ls_mu, ls_sd = (float(np.ravel(v)[0]) for v in q["ls_log__"])
    ls_mean = float(np.exp(ls_mu + 0.5 * ls_sd ** 2))
    noise_mu, noise_sd = q["noise_log__"]
    noise_mean = np.exp(noise_mu + 0.5 * noise_sd ** 2)

    hist = np.asarray(approx.hist, dtype=np.float64)
    tail = hist[-min(100, len(hist)):]
    final_loss = float(np.mean(tail[np.isfinite(tail)]))

    draws_info = {}
    if args.draws > 0:
        idata = approx.sample(args.draws, random_seed=args.seed)
        post = idata.posterior
        r_draw_mean = post["r"].values.reshape(-1, N).mean(axis=0)
        draws_info = {
            "draws": args.draws,
            "ls_mean_draws": float(post["ls"].values.mean()),
            "noise_mean_draws_avg": float(post["noise"].values.mean()),
            "r_draws_vs_qmean_max_abs_diff": float(np.max(np.abs(r_draw_mean - r_mean))),
        }

    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "rewards.csv"), "w") as f:
        f.write("reward\n")
        for v in r_mean:
            f.write(f"{v:.17g}\n")
    with open(os.path.join(args.out, "elbo.csv"), "w") as f:
        f.write("iter,loss\n")
        for k, v in enumerate(hist):
            f.write(f"{k},{v:.17g}\n")
    timing = {
        "n_states": int(N),
        "dim": int(d),
        "n_pairs": int(P),
        "iterations": int(n_iter),
        "time_iters_mode": args.time_iters is not None,
        "seed": args.seed,
        "learning_rate": args.learning_rate,
        "build_s": build_s,
        "compile_s": compile_s,
        "compile_s_note": "pm.fit entry -> end of 1st step (ADVI init + pytensor compile + 1 iteration)",
        "fit_s": fit_s,
        "fit_s_note": f"wall time of the remaining {n_iter - 1} steps",
        "s_per_iter": s_per_iter,
        "total_fit_call_s": t_end - t0,
        "ls_mean": ls_mean,
        "ls_mean_note": "exact q-mean exp(mu + sd^2/2) of the log-normal q(ls)",
        "ls_q_median": float(np.exp(ls_mu)),
        "ls_log_mu": ls_mu,
        "ls_log_sd": ls_sd,
        "noise_mean_avg": float(np.mean(noise_mean)),
        "final_elbo": -final_loss,
        "final_loss": final_loss,
        "final_elbo_note": "approx.hist holds the loss = -ELBO (1-sample MC estimate); "
                           "final_loss = mean of its last 100 finite values, final_elbo = -final_loss",
        "pymc_version": pm.__version__,
        "pytensor_version": pytensor.__version__,
        "numpy_version": np.__version__,
        "pytensor_blas": blas,
        "floatX": pytensor.config.floatX,
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }
    timing.update(draws_info)
    with open(os.path.join(args.out, "timing.json"), "w") as f:
        json.dump(timing, f, indent=2)
    print(json.dumps({k: timing[k] for k in
                      ("n_states", "n_pairs", "iterations", "compile_s", "fit_s",
                       "s_per_iter", "ls_mean", "final_elbo")}))


if __name__ == "__main__":
    main()

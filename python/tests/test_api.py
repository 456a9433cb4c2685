"""The Python API: demonstrations, fit, predict, save/load, pairs, metrics, errors."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np
import pytest

import ptrank
from conftest import ramp_demos

FAST_GP = {"advi": {"max_iterations": 400}}


def test_demonstrations_keep_shapes_and_scale_uint8(tmp_path: Path) -> None:
    frames = np.arange(3 * 4 * 5, dtype=np.uint8).reshape(3, 4, 5)
    d = ptrank.Demonstrations([frames, frames[::-1].astype(np.float64) / 255.0, np.linspace(0, 1, 4)[:, None, None].repeat(4, 1).repeat(5, 2)])
    assert len(d) == 3
    assert d.lengths == [3, 3, 4]
    assert d.obs_shape == (4, 5)
    assert d.total_frames == 10
    assert d[0].dtype == np.float32 and d[0].shape == (3, 4, 5)
    np.testing.assert_allclose(d[0], frames / 255.0, rtol=1e-6)
    np.testing.assert_array_equal(d[-2], d[1])
    assert d.stacked().shape == (10, 4, 5)
    with pytest.raises(IndexError):
        d[3]
    # 1-D arrays are sequences of scalar states, for predict too.
    scalar = ptrank.Demonstrations([np.arange(5.0), np.arange(4.0)])
    assert scalar.obs_shape == (1,)
    model = ptrank.fit(scalar, config=FAST_GP)
    np.testing.assert_array_equal(model(np.arange(5.0)), model(np.arange(5.0)[:, None]))
    assert isinstance(model.predict(np.float64(2.0))[0], float)
    # .npz round trip through the CLI's reader.
    d.save(tmp_path / "d.npz")
    back = ptrank.load_demos(tmp_path / "d.npz")
    assert back.lengths == d.lengths
    for i in range(len(d)):
        np.testing.assert_array_equal(back[i], d[i])


@pytest.mark.parametrize(
    "arrays, message",
    [
        ([np.zeros((1, 2))], "at least 2"),
        ([np.array([[0.0], [np.nan]])], "not finite"),
        ([np.zeros((3, 2)), np.zeros((3, 3))], "shape"),
        ([np.zeros((3, 2), dtype=np.int64)], "dtype"),
        ([np.array([[1e39], [0.0]])], "float32"),
        ([], "no demonstrations"),
        ([np.zeros((3, 2)), [[0.0, 1.0], [2.0]]], r"demonstration 1: cannot be read as one array \(.*inhomogeneous"),
        ([np.zeros((3, 0))], r"demonstration 0: observations of shape \[0\] hold no values"),
    ],
)
def test_bad_demonstrations_raise_value_error(arrays: list, message: str) -> None:
    with pytest.raises(ptrank.InvalidInputError, match=message) as e:
        ptrank.Demonstrations(arrays)
    assert isinstance(e.value, ValueError) and isinstance(e.value, ptrank.PtrankError)


def test_bad_inputs_raise_with_the_clis_message(tmp_path: Path, demos_list: list) -> None:
    d = ptrank.Demonstrations(demos_list)
    with pytest.raises(ValueError, match="unknown learner `nope`"):
        ptrank.fit(d, "nope")
    with pytest.raises(ValueError, match="unknown field `nope`"):
        ptrank.fit(d, config={"advi": {"nope": 1}})
    with pytest.raises(ValueError, match="encoder= does not apply to gp-ptr"):
        vae_like = ptrank.fit(d, config=FAST_GP)
        ptrank.fit(d, encoder=vae_like)
    with pytest.raises(ValueError, match=r"comparisons: expected shape \[P, 4\]"):
        ptrank.fit(d, comparisons=np.zeros((3, 3), dtype=np.int64))
    with pytest.raises(ValueError, match="not an integer type"):
        ptrank.fit(d, comparisons=np.zeros((3, 4)))
    with pytest.raises(ValueError, match="names demonstration 7"):
        ptrank.fit(d, comparisons=np.array([[7, 0, 1, 1]]))
    with pytest.raises(FileNotFoundError, match="missing.npz"):
        ptrank.load_demos(tmp_path / "missing.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="bad.npz"):
        ptrank.load_demos(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="not a ptrank model folder"):
        ptrank.load_model(tmp_path)
    model = ptrank.fit(d, config=FAST_GP)
    with pytest.raises(ValueError, match=r"do not match the model's observation shape \[2\]"):
        model.predict(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="not finite"):
        model.predict(np.array([[0.0, np.inf]]))
    with pytest.raises(ValueError, match=r"got a Demonstrations; predict takes an array \[n, 2\]"):
        model.predict(d)
    with pytest.raises(ValueError, match="is a file, not a model folder"):
        ptrank.load_model(tmp_path / "bad.npz")
    for seed in (-1, 2**70, "1"):
        with pytest.raises(ptrank.InvalidInputError, match="seed must be an integer from 0 to 2"):
            ptrank.fit(d, seed=seed, config=FAST_GP)
    with pytest.raises(ptrank.InvalidInputError, match="seed must be"):
        ptrank.sample_pairs(d.lengths, pairs=5, seed=-3)
    with pytest.raises(ValueError, match=r"the \[pairs\] settings are not used: the comparisons are given"):
        ptrank.fit(d, comparisons=np.array([[0, 0, 1, 1]]), config={"pairs": {"count": 100}})
    config = tmp_path / "c.toml"
    config.write_text("[advi]\nmax_iterations = 'many'\n")
    with pytest.raises(ValueError, match="c.toml"):
        ptrank.fit(d, config=config)


def test_fit_recovers_time_order_and_reruns_bit_for_bit(demos_list: list) -> None:
    d = ptrank.Demonstrations(demos_list)
    a = ptrank.fit(d, "gp-ptr", seed=3, config=FAST_GP)
    b = ptrank.fit(d, "gp-ptr", seed=3, config=FAST_GP)
    c = ptrank.fit(d, "gp-ptr", seed=4, config=FAST_GP)
    frames = d.stacked()
    mean_a, std_a = a.predict(frames)
    mean_b, std_b = b.predict(frames)
    np.testing.assert_array_equal(mean_a, mean_b)
    np.testing.assert_array_equal(std_a, std_b)
    assert not np.array_equal(mean_a, c.predict(frames)[0])
    assert mean_a.dtype == np.float64 and (std_a > 0).all()
    # Later frames are better inside each demonstration.
    start = 0
    for t in d.lengths:
        assert ptrank.spearman(mean_a[start : start + t], np.arange(t)) > 0.8
        start += t
    np.testing.assert_array_equal(a(frames), mean_a)
    one_mean, one_std = a.predict(frames[0])
    # One observation is a batch of one (the variance's sums may differ in the last bit).
    assert one_mean == pytest.approx(mean_a[0], rel=1e-12) and one_std == pytest.approx(std_a[0], rel=1e-12)
    assert a.learner == "gp-ptr" and a.obs_shape == (2,) and a.seed == 3
    assert a.config["advi"]["max_iterations"] == 400
    assert a.summary and a.summary[0].startswith("fitted gp-ptr")


def test_at_training_states_posterior_changes_only_the_fitted_frames(demos_list: list) -> None:
    d = ptrank.Demonstrations(demos_list)
    smooth = ptrank.fit(d, seed=2, config=FAST_GP)
    post = ptrank.fit(d, seed=2, config={**FAST_GP, "at_training_states": "posterior"})
    assert smooth.config["at_training_states"] == "smooth" and post.config["at_training_states"] == "posterior"
    frames = d.stacked()
    assert not np.array_equal(post.predict(frames)[0], smooth.predict(frames)[0])
    elsewhere = frames + np.float32(0.013)
    for a, b in zip(post.predict(elsewhere), smooth.predict(elsewhere)):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="posterior"):
        ptrank.fit(d, config={"at_training_states": "raw"})


def test_arrays_npz_and_imitation_give_the_same_model(tmp_path: Path, demos_list: list) -> None:
    from_arrays = ptrank.Demonstrations(demos_list)
    from_arrays.save(tmp_path / "demos.npz")
    from_npz = ptrank.load_demos(tmp_path / "demos.npz")
    from_imitation = ptrank.from_imitation([SimpleNamespace(obs=a, acts=np.zeros(len(a) - 1)) for a in demos_list])
    frames = from_arrays.stacked()
    preds = [ptrank.fit(d, seed=1, config=FAST_GP).predict(frames)[0] for d in (from_arrays, from_npz, from_imitation)]
    np.testing.assert_array_equal(preds[0], preds[1])
    np.testing.assert_array_equal(preds[0], preds[2])
    with pytest.raises(ValueError, match="no .obs"):
        ptrank.from_imitation([object()])
    with pytest.raises(ptrank.InvalidInputError, match="takes a list of trajectories"):
        ptrank.from_imitation(SimpleNamespace(obs=demos_list[0]))
    with pytest.raises(ptrank.InvalidInputError, match="demonstration 0: cannot be read as one array"):
        ptrank.from_imitation([SimpleNamespace(obs=[[0.0, 1.0], [2.0]])])


def test_save_then_load_predicts_the_same(tmp_path: Path, demos_list: list) -> None:
    d = ptrank.Demonstrations(demos_list)
    for learner, config in [("gp-ptr", FAST_GP), ("ml-ptr", {"states": {"epochs": 3}}), ("t-rex", None)]:
        model = ptrank.fit(d, learner, seed=0, config=config)
        out = tmp_path / learner
        model.save(out)
        back = ptrank.load_model(out)
        assert back.learner == learner and back.seed == 0
        assert back.config == model.config
        frames = d.stacked()
        for x, y in zip(model.predict(frames), back.predict(frames)):
            np.testing.assert_array_equal(x, y)
        model.save(out)  # a folder ptrank wrote is replaced
    # A folder ptrank did not write is never replaced.
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "thesis.tex").write_text("keep me")
    with pytest.raises(ValueError, match="thesis.tex|not ptrank's|not empty"):
        model.save(theirs)
    assert (theirs / "thesis.tex").read_text() == "keep me"
    # Nor a file of one's own added to a folder ptrank wrote, nor a file ptrank did not write.
    (out / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="holds notes.txt, which is not part of the output"):
        model.save(out)
    assert (out / "notes.txt").read_text() == "mine"
    table = tmp_path / "table.npz"
    np.savez(table, scores=np.arange(3))
    with pytest.raises(ValueError, match="is not replaced"):
        d.save(table)
    assert list(np.load(table).keys()) == ["scores"]


def test_given_comparisons_are_the_supervision(demos_list: list) -> None:
    d = ptrank.Demonstrations(demos_list)
    pairs = ptrank.sample_pairs(d.lengths, pairs=300, seed=0)
    forward = ptrank.fit(d, comparisons=pairs, config=FAST_GP)
    backward = pairs.copy()
    backward[:, 3] = 0  # "earlier is better"
    reverse = ptrank.fit(d, comparisons=backward, config=FAST_GP)
    frames = d[0]
    assert ptrank.spearman(forward(frames), np.arange(len(frames))) > 0.8
    assert ptrank.spearman(reverse(frames), np.arange(len(frames))) < -0.8


def test_sample_pairs() -> None:
    p = ptrank.sample_pairs([5, 9], pairs=40, seed=2)
    assert p.dtype == np.int64 and p.shape == (40, 4)
    assert (p[:, 1] < p[:, 2]).all() and (p[:, 3] == 1).all()
    assert (p[:, 0] == 0).sum() == 20  # balanced between demonstrations
    assert (p[p[:, 0] == 0][:, 2] < 5).all() and (p[:, 2] < 9).all()
    np.testing.assert_array_equal(p, ptrank.sample_pairs([5, 9], pairs=40, seed=2))
    assert not np.array_equal(p, ptrank.sample_pairs([5, 9], pairs=40, seed=3))
    assert ptrank.sample_pairs([5, 9]).shape == (140, 4)  # 10 per frame
    swapped = ptrank.sample_pairs([6], pairs=5, swapped=True)
    assert swapped.shape == (10, 4) and (swapped[1::2, 3] == 0).all()
    with pytest.raises(ValueError, match="at least 2 frames"):
        ptrank.sample_pairs([5, 1])
    with pytest.raises(ValueError, match="comparisons asked for"):
        ptrank.sample_pairs([5], pairs=10**12)
    for bad in (-5, 2.0, True, "3"):
        with pytest.raises(ptrank.InvalidInputError, match=f"pairs must be a non-negative integer, got {bad!r}"):
            ptrank.sample_pairs([5, 9], pairs=bad)
    with pytest.raises(ptrank.InvalidInputError, match="min_gap must be a non-negative integer, got -1"):
        ptrank.sample_pairs([5, 9], min_gap=-1)
    # NumPy integers are integers.
    np.testing.assert_array_equal(ptrank.sample_pairs([5, 9], pairs=np.int64(40), seed=2, min_gap=np.uint8(1)), p)


def test_rank_metrics_match_closed_forms() -> None:
    # One discordant pair of six: tau = (5 - 1) / 6; rho = 1 - 6 * 2 / (4 * 15).
    assert ptrank.kendall_tau([1, 2, 3, 4], [1, 2, 4, 3]) == pytest.approx(4 / 6)
    assert ptrank.spearman(np.array([1.0, 2, 3, 4]), [1, 2, 4, 3]) == pytest.approx(0.8)
    assert np.isnan(ptrank.kendall_tau([1, 1, 1], [1, 2, 3]))
    with pytest.raises(ValueError, match="3 values but b has 2"):
        ptrank.spearman([1, 2, 3], [1, 2])


def test_every_learner_is_listed() -> None:
    names = ptrank.learners()
    for name in ["gp-ptr", "gp-ltr", "gp-me-irl", "t-rex", "d-rex", "ml-ptr", "ml-ptr-vae", "vae", "gp-ptr-vae"]:
        assert name in names and names[name]


def test_bayes_opt_ucb_finds_a_smooth_bump() -> None:
    peak = np.array([0.02, 0.03, 0.012])

    def reward(p: np.ndarray) -> float:
        return float(np.exp(-np.sum((p - peak) ** 2) / (2 * 0.008**2)))

    bo = ptrank.BayesOptUcb([0, 0, 0], [0.05, 0.05, 0.03], seed=0, max_steps=60)
    assert bo.best() is None
    for _ in range(60):
        if bo.converged:
            break
        pose = bo.ask()
        assert pose.shape == (3,) and (pose >= 0).all() and (pose <= [0.05, 0.05, 0.03]).all()
        bo.tell(pose, reward(pose))
    best, mean = bo.best()
    assert np.linalg.norm(best - peak) < 0.004, (best, peak)
    poses, rewards = bo.history()
    assert poses.shape == (bo.steps, 3) and rewards.max() > 0.8
    mu, sd = bo.posterior(peak[None])
    assert mu.shape == (1,) and sd[0] >= 0
    assert bo.config["beta"] == 1.0
    with pytest.raises(ValueError, match="unknown field `betta`"):
        ptrank.BayesOptUcb([0, 0, 0], [1, 1, 1], betta=2.0)
    with pytest.raises(ValueError, match="lower"):
        ptrank.BayesOptUcb([1, 0, 0], [0, 1, 1])


LONG_FIT = """
import signal, sys, numpy as np, ptrank
# A process started in the background by a shell inherits SIGINT ignored, and Python then
# installs no KeyboardInterrupt handler; restore it so the test does not depend on how it runs.
signal.signal(signal.SIGINT, signal.default_int_handler)
{setup}
rng = np.random.default_rng(0)
demos = [np.cumsum(rng.normal(size=(400, 4)), 0).astype(np.float32) for _ in range(4)]
print("fitting", flush=True)
try:
    ptrank.fit(demos, "ml-ptr", config={{"states": {{"epochs": 100000}}}}, progress={progress})
except KeyboardInterrupt:
    print("interrupted", flush=True)
    sys.exit(7)
print("finished", flush=True)
"""


def cpu_seconds(pid: int) -> float | None:
    """CPU time (user + system) of process `pid` so far, from /proc; None where there is none."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def interrupted_fit(tmp_path: Path, setup: str = "", progress: bool = False) -> tuple[int, str]:
    """Runs a long fit in a subprocess and sends one SIGINT once the fit has been computing
    for 0.5 s of CPU time (so the signal lands inside it, however loaded the machine is);
    returns (exit code, stdout)."""
    import signal
    import time

    script = tmp_path / "long_fit.py"
    script.write_text(LONG_FIT.format(setup=setup, progress=progress))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "fitting"
    start = cpu_seconds(proc.pid)
    if start is None:  # no /proc: wait instead
        time.sleep(1.5)
    else:
        deadline = time.monotonic() + 300
        while (cpu_seconds(proc.pid) or 0.0) - start < 0.5:
            assert proc.poll() is None, "the fit ended before it was interrupted"
            assert time.monotonic() < deadline, "the fit did not compute for 0.5 s within 300 s"
            time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=60)
    finally:
        proc.kill()
    return proc.returncode, out


def test_ctrl_c_during_fit_raises_keyboard_interrupt(tmp_path: Path) -> None:
    code, out = interrupted_fit(tmp_path)
    assert code == 7 and "interrupted" in out


def test_ctrl_c_while_progress_is_written_in_python(tmp_path: Path) -> None:
    # A sys.stderr written in Python (Jupyter, pytest's capture) runs the SIGINT handler inside
    # write(); the KeyboardInterrupt raised there must still stop the fit. Most of the waiting
    # happens inside this write(), so the signal lands there.
    setup = textwrap.dedent(
        """
        import io, time

        class Slow(io.StringIO):
            def write(self, s):
                time.sleep(0.2)
                return super().write(s)

        sys.stderr = Slow()
        """
    )
    code, out = interrupted_fit(tmp_path, setup=setup, progress=True)
    assert code == 7 and "interrupted" in out

def test_fit_and_predict_release_the_gil(demos_list: list) -> None:
    import threading

    d = ptrank.Demonstrations(demos_list)

    def runs_beside(call: Callable[[], Any]) -> tuple[bool, Any]:
        """Whether this thread runs Python while `call` runs in another; and its result."""
        entered, done = threading.Event(), threading.Event()
        out: dict = {}

        def work() -> None:
            entered.set()
            try:
                out["value"] = call()
            except BaseException as e:  # re-raised below, in the test's thread
                out["error"] = e
            done.set()

        old = sys.getswitchinterval()
        # A thread holding the GIL is not asked to give it up for 30 s: a call that held it
        # would run to its end (and `done` be set) before this thread ran again.
        sys.setswitchinterval(30.0)
        try:
            worker = threading.Thread(target=work)
            worker.start()
            entered.wait()
            # This thread gets here only once `call` has let the GIL go; it then keeps the GIL
            # (30 s interval), so `call` is still running unless it never let go before ending.
            beside = not done.is_set()
            worker.join()
        finally:
            sys.setswitchinterval(old)
        if "error" in out:
            raise out["error"]
        return beside, out["value"]

    beside, model = runs_beside(lambda: ptrank.fit(d, "ml-ptr", config={"states": {"epochs": 300}}))
    assert beside, "fit held the GIL"
    assert model.learner == "ml-ptr"
    many = np.repeat(np.concatenate(demos_list), 50_000, axis=0)
    beside, (mean, _) = runs_beside(lambda: model.predict(many))
    assert beside, "predict held the GIL"
    assert mean.shape == (len(many),)


def test_config_takes_any_mapping_and_refuses_self_nesting(demos_list: list) -> None:
    import types

    d = ptrank.Demonstrations(demos_list)
    model = ptrank.fit(d, config=types.MappingProxyType({"advi": types.MappingProxyType({"max_iterations": 300})}))
    assert model.config["advi"]["max_iterations"] == 300
    loop: list = []
    loop.append(loop)
    with pytest.raises(ValueError, match="nested more than"):
        ptrank.fit(d, config={"advi": {"x": loop}})

"""Python and the `ptrank` command give the same models and read each other's model folders."""

from __future__ import annotations

import csv
import subprocess
from pathlib import Path

import numpy as np
import pytest

import ptrank
from conftest import ramp_demos

CASES = [
    ("gp-ptr", "[advi]\nmax_iterations = 400\n"),
    ("ml-ptr", "[states]\nepochs = 3\n"),
]


def run_cli(*args: str) -> str:
    done = subprocess.run(list(args), capture_output=True, text=True)
    if done.returncode != 0:
        pytest.fail(f"{' '.join(args)} exited with {done.returncode}: {done.stderr.strip()}")
    return done.stdout


def cli_predict(ptrank_bin: str, model: Path, demos: Path) -> tuple[np.ndarray, np.ndarray]:
    out = run_cli(ptrank_bin, "predict", "--model", str(model), "--demos", str(demos))
    rows = list(csv.DictReader(out.splitlines()))
    return (
        np.array([float(r["reward_mean"]) for r in rows]),
        np.array([float(r["reward_std"]) for r in rows]),
    )


@pytest.mark.parametrize("learner, config_text", CASES)
def test_cli_and_python_fit_the_same_model(tmp_path: Path, ptrank_bin: str, learner: str, config_text: str) -> None:
    demos = ptrank.Demonstrations(ramp_demos(seed=2))
    npz = tmp_path / "demos.npz"
    demos.save(npz)
    config = tmp_path / "config.toml"
    config.write_text(config_text)
    cli_dir = tmp_path / "cli-model"
    run_cli(ptrank_bin, "fit", "--demos", str(npz), "--learner", learner, "--seed", "5", "--config", str(config), "--out", str(cli_dir))
    py_model = ptrank.fit(demos, learner, seed=5, config=config)
    frames = demos.stacked()
    # The CLI's folder, read in Python: the same predictions, bit for bit.
    cli_model = ptrank.load_model(cli_dir)
    assert cli_model.config == py_model.config and cli_model.seed == 5
    for x, y in zip(cli_model.predict(frames), py_model.predict(frames)):
        np.testing.assert_array_equal(x, y)
    # Python's folder, read by the CLI (its CSV prints shortest round-trip floats).
    py_dir = tmp_path / "py-model"
    py_model.save(py_dir)
    mean, std = cli_predict(ptrank_bin, py_dir, npz)
    np.testing.assert_array_equal(mean, py_model.predict(frames)[0])
    np.testing.assert_array_equal(std, py_model.predict(frames)[1])


def test_imitation_layouts_written_by_the_cli(tmp_path: Path, ptrank_bin: str) -> None:
    common = ["simulate", "demos", "--env", "pendulum", "--count", "2", "--expert-steps", "2048", "--seed", "1"]
    legacy = tmp_path / "legacy.npz"
    run_cli(ptrank_bin, *common, "--format", "imitation", "--out", str(legacy))
    with np.load(legacy, allow_pickle=True) as z:
        infos = z["infos"]
        # A NumPy object array of dicts, as numpy itself writes one (imitation's legacy layout).
        assert isinstance(infos, np.ndarray) and infos.dtype == object
        assert len(infos) == len(z["acts"]) and all(i == {} for i in infos)
    hf = tmp_path / "hf"
    run_cli(ptrank_bin, *common, "--format", "imitation-hf", "--out", str(hf))
    assert (hf / "state.json").is_file() and (hf / "dataset_info.json").is_file()
    a, b = ptrank.load_demos(legacy), ptrank.load_demos(hf)
    assert a.lengths == b.lengths and a.obs_shape == b.obs_shape == (3,)
    for i in range(len(a)):
        np.testing.assert_array_equal(a[i], b[i])

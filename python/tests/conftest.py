"""Shared fixtures: small demonstrations and the `ptrank` binary for CLI-agreement tests."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


def ramp_demos(seed: int = 0, n: int = 3, dim: int = 2) -> list[np.ndarray]:
    """Demonstrations that move towards a goal at the origin: later frames are closer."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        t = 12 + 3 * i
        start = rng.normal(size=dim) * 2.0
        frac = np.linspace(0.0, 1.0, t)[:, None]
        path = start * (1.0 - frac) + rng.normal(scale=0.05, size=(t, dim))
        out.append(path.astype(np.float32))
    return out


@pytest.fixture
def demos_list() -> list[np.ndarray]:
    return ramp_demos()


@pytest.fixture
def ptrank_bin() -> str:
    """The CLI binary: $PTRANK_BIN (CI sets it, so a missing binary fails there), else the
    release build in this checkout, else `ptrank` on PATH; skipped when none exists."""
    given = os.environ.get("PTRANK_BIN")
    if given:
        assert Path(given).is_file(), f"PTRANK_BIN={given} does not exist"
        return given
    built = REPO / "target" / "release" / "ptrank"
    if built.is_file():
        return str(built)
    found = shutil.which("ptrank")
    if found:
        return found
    pytest.skip("no ptrank binary (set PTRANK_BIN or run cargo build --release)")

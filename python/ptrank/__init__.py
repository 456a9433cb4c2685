"""ptrank: reward learning from exploratory demonstrations by probabilistic temporal ranking.

A thin layer over ptrank's Rust library, the same functions the ``ptrank`` command calls:
NumPy arrays in and out, every learner of ``ptrank fit --learner`` (:func:`learners`), and the
CLI's model folders both ways.

>>> import numpy as np, ptrank
>>> demos = ptrank.Demonstrations([np.linspace(0, 1, 20)[:, None], np.linspace(0.2, 1, 15)[:, None]])
>>> model = ptrank.fit(demos, "gp-ptr", seed=0)
>>> mean, std = model.predict(np.array([[0.0], [1.0]]))
>>> bool(mean[1] > mean[0])
True

Optional wrappers: :mod:`ptrank.gym` (gymnasium) and :mod:`ptrank.sb3` (Stable-Baselines3).
"""

from __future__ import annotations

from typing import Any, Iterable

from ._errors import FileError, FitError, InvalidInputError, MissingFileError, PtrankError
from ._ptrank import (
    BayesOptUcb,
    Demonstrations,
    RewardModel,
    __version__,
    fit,
    kendall_tau,
    learners,
    load_demos,
    load_model,
    sample_pairs,
    spearman,
)

__all__ = [
    "BayesOptUcb",
    "Demonstrations",
    "FileError",
    "FitError",
    "InvalidInputError",
    "MissingFileError",
    "PtrankError",
    "RewardModel",
    "__version__",
    "fit",
    "from_imitation",
    "kendall_tau",
    "learners",
    "load_demos",
    "load_model",
    "sample_pairs",
    "spearman",
]


def from_imitation(trajectories: Iterable[Any]) -> Demonstrations:
    """Demonstrations from imitation's ``Trajectory`` objects (or anything with an ``.obs`` array).

    imitation is not needed: any object whose ``obs`` is an array ``[T, *obs_shape]`` of float32,
    float64 or uint8 works, as for :class:`Demonstrations` (imitation stores ``T = steps + 1``
    observations, the last one after the final action).
    """
    if hasattr(trajectories, "obs"):
        raise InvalidInputError("from_imitation takes a list of trajectories; wrap a single one in a list")
    arrays = []
    for i, t in enumerate(trajectories):
        obs = getattr(t, "obs", None)
        if obs is None:
            raise InvalidInputError(f"trajectory {i}: has no .obs array (expected imitation's Trajectory or any object with .obs)")
        if type(obs).__name__ == "DictObs" or isinstance(obs, dict):
            raise InvalidInputError(f"trajectory {i}: dictionary observations are not supported; give one array per trajectory")
        arrays.append(obs)  # read (and refused, naming "demonstration {i}") by Demonstrations
    if not arrays:
        raise InvalidInputError("no trajectories were given")
    return Demonstrations(arrays)

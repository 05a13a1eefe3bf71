"""The ground-and-ceiling CPPN of Parkour: a numpy forward pass over the original weights.

The network maps each of 200 positions along the track, with the task's 3-D input vector theta,
to two heights (ground, ceiling). Row k of its input is [k / 199, theta_0, theta_1, theta_2];
then five bias-free layers: tanh(4x64), softplus(64x64), tanh(64x64), softplus(64x64) and a
linear 64x2 head. Everything is float32, as the original TensorFlow graph computed it.

The weights are the original repository's trained-free checkpoint (MIT licence, shipped with its
notice in ``env_service/data/parkour/``): the easy / medium / hard input boxes and every test task
refer to these exact weights, so no other set can stand in for them.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

WEIGHTS_FILE = Path(__file__).resolve().parent.parent / "data" / "parkour" / "parkour_cppn_original_weights.npz"
N_POINTS = 200
INPUT_DIM = 3
_LAYERS = ("h1", "h2", "h3", "h4", "out")


@lru_cache(maxsize=1)
def weights() -> tuple[np.ndarray, ...]:
    """The five weight matrices (float32, [in, out]), loaded once."""
    with np.load(WEIGHTS_FILE) as data:
        mats = tuple(np.ascontiguousarray(data[name], dtype=np.float32) for name in _LAYERS)
    shapes = [m.shape for m in mats]
    if shapes != [(INPUT_DIM + 1, 64), (64, 64), (64, 64), (64, 64), (64, 2)]:
        raise RuntimeError(f"{WEIGHTS_FILE.name}: unexpected weight shapes {shapes}")
    return mats


def _softplus(z: np.ndarray) -> np.ndarray:
    # ln(1 + e^z) without overflow for large z.
    return np.logaddexp(np.float32(0.0), z).astype(np.float32, copy=False)


def forward(theta) -> np.ndarray:
    """Raw CPPN output for input vector ``theta``: a (200, 2) float32 array (ground, ceiling)."""
    theta = np.asarray(theta, dtype=np.float32).reshape(-1)
    if theta.shape != (INPUT_DIM,):
        raise ValueError(f"the CPPN takes {INPUT_DIM} input values, got {theta.shape[0]}")
    if not np.isfinite(theta).all():
        raise ValueError(f"CPPN input must be finite, got {theta.tolist()}")
    w1, w2, w3, w4, w5 = weights()
    x = np.empty((N_POINTS, INPUT_DIM + 1), dtype=np.float32)
    x[:, 0] = np.arange(N_POINTS, dtype=np.float32) / np.float32(N_POINTS - 1)
    x[:, 1:] = theta
    h = np.tanh(x @ w1)
    h = _softplus(h @ w2)
    h = np.tanh(h @ w3)
    h = _softplus(h @ w4)
    return h @ w5

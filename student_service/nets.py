"""Torch helpers shared by the SAC and PPO students: device choice, MLPs, seeded initialisation and
RNG state capture.

Seeding convention (both students): every agent owns its random generators and never touches
torch's or numpy's global RNG.

* ``init_gen`` -- a CPU ``torch.Generator`` seeded with ``seed``: all weight initialisations
  (also the forgetting student's re-initialisations). Weights are drawn on the CPU and then moved,
  so the same seed gives the same initial weights on every device.
* ``noise_gen`` -- a ``torch.Generator`` on the agent's device seeded with ``seed + 1``: policy
  noise and (PPO) minibatch permutations.
* ``np_rng`` -- a ``numpy.random.Generator`` (PCG64) seeded with ``seed + 2``: SAC's uniform
  warm-up actions and replay-buffer indices.

All three are part of ``state_dict()``, so a resumed agent draws exactly the numbers an
uninterrupted one would (bitwise on CPU; CUDA kernels are not guaranteed to be deterministic).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import torch
from torch import nn


def pick_device(name: str = "auto") -> torch.device:
    """``"auto"``: CUDA when available, else CPU; otherwise the named device."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def mlp(sizes: Sequence[int], activation: type[nn.Module] = nn.ReLU, last_activation: bool = False) -> nn.Sequential:
    """Linear layers ``sizes[0] -> sizes[1] -> ...`` with ``activation`` between them (and after the
    last one when ``last_activation``)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or last_activation:
            layers.append(activation())
    return nn.Sequential(*layers)


@torch.no_grad()
def init_default_(module: nn.Module, gen: torch.Generator) -> None:
    """torch's default Linear initialisation (U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights and
    biases), drawn from ``gen`` instead of the global RNG."""
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            bound = 1.0 / math.sqrt(layer.in_features)
            layer.weight.uniform_(-bound, bound, generator=gen)
            layer.bias.uniform_(-bound, bound, generator=gen)


@torch.no_grad()
def init_orthogonal_(layer: nn.Linear, gen: torch.Generator, gain: float) -> None:
    """Orthogonal weights with ``gain`` and zero biases (the OpenAI Baselines PPO initialisation)."""
    nn.init.orthogonal_(layer.weight, gain=gain, generator=gen)
    layer.bias.zero_()


def make_generators(seed: int, device: torch.device) -> tuple[torch.Generator, torch.Generator, np.random.Generator]:
    init_gen = torch.Generator(device="cpu").manual_seed(int(seed))
    noise_gen = torch.Generator(device=device).manual_seed(int(seed) + 1)
    np_rng = np.random.Generator(np.random.PCG64(int(seed) + 2))
    return init_gen, noise_gen, np_rng


def generators_state(init_gen: torch.Generator, noise_gen: torch.Generator, np_rng: np.random.Generator) -> dict[str, Any]:
    return {"init": init_gen.get_state(), "noise": noise_gen.get_state(), "numpy": np_rng.bit_generator.state}


def load_generators_state(state: dict[str, Any], init_gen: torch.Generator, noise_gen: torch.Generator,
                          np_rng: np.random.Generator) -> None:
    init_gen.set_state(state["init"])
    noise_gen.set_state(state["noise"])
    np_rng.bit_generator.state = state["numpy"]


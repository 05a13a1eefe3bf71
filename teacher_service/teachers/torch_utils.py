"""Helpers shared by the neural teachers (GoalGAN, Setter-Solver, SPDL); torch is imported lazily.

This module owns:

* :func:`require_torch` / :func:`torch_available`: the one place that imports the optional torch
  extra, turning its absence into :class:`TorchUnavailableError` ("teacher 'goal_gan' needs torch:
  pip install .[torch]"), so the package imports and lists every teacher without torch;
* seeded randomness without global side effects: :func:`torch_seed` draws a torch seed from a
  teacher's numpy RNG, :func:`make_generator` builds a ``torch.Generator`` from it and
  :func:`generator_state` / :func:`set_generator_state` (de)serialise its state as a uint8 array;
  torch's global RNG (``torch.manual_seed``) is never used or touched;
* :func:`mlp`: a ``torch.nn.Sequential`` of linear layers whose weights are drawn from an explicit
  generator (Linear layers are built with ``skip_init``, so building one consumes no global RNG);
* :func:`module_state` / :func:`load_module_state` and :func:`optimizer_state` /
  :func:`load_optimizer_state`: network weights and optimiser state as plain numpy structures that
  ``teacher_service.state.pack_state`` stores losslessly, which is what lets a training step be a
  pure function of numpy inputs run as a ``deferred.Deferred``;
* :func:`linear_layers` / :func:`numpy_mlp`: the same MLPs evaluated in numpy from those weights, so
  sampling a task (the request path) never runs torch;
* :func:`mark_fit_worker` / :func:`fit_worker_threads`: the thread policy of training steps.

Threads: torch's intra-op thread count is process-wide, so a teacher never sets it where it runs.
Its thread pool makes these tiny operations far slower on a busy machine, so the daemon's fit
workers, processes that only run such steps, call :func:`mark_fit_worker` and every step calls
:func:`fit_worker_threads`, which there sets one thread (and imports what torch's optimisers import
on their first construction, so the first step does not pay for it).  Inline (no pool) a step uses
whatever the process has set.  The thread count does not change the results.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

import numpy as np

TORCH_HINT = "pip install .[torch]"
_SEED_LIMIT = 2**63 - 1


class TorchUnavailableError(ValueError):
    """A teacher that needs torch was asked for where torch is not installed."""


def require_torch(teacher: str) -> Any:
    """The torch module, or TorchUnavailableError naming ``teacher`` and how to install it."""
    try:
        import torch
    except ImportError:
        raise TorchUnavailableError(f"teacher {teacher!r} needs torch: {TORCH_HINT}") from None
    return torch


def torch_available() -> bool:
    try:
        require_torch("-")
    except TorchUnavailableError:
        return False
    return True


_FIT_WORKER = False


def mark_fit_worker() -> None:
    """Declare this process a dedicated fit worker (the daemon's pool initializer calls it)."""
    global _FIT_WORKER
    _FIT_WORKER = True


def fit_worker_threads() -> None:
    """In a fit worker, run torch on one thread; elsewhere leave the process's setting alone.

    In a fit worker it also imports ``torch._dynamo``, which torch's optimisers import on their
    first construction and which the first training step, and so the first install, would otherwise
    pay for (the daemon calls this when it warms a worker up)."""
    if _FIT_WORKER:
        import torch
        import torch._dynamo  # noqa: F401  (a dictionary look-up once imported)

        if torch.get_num_threads() != 1:
            torch.set_num_threads(1)


# --- randomness ---------------------------------------------------------------------------------


def torch_seed(rng: np.random.Generator) -> int:
    """A seed for a torch generator, drawn from a numpy RNG."""
    return int(rng.integers(_SEED_LIMIT))


def make_generator(seed: int) -> Any:
    import torch

    generator = torch.Generator(device="cpu")
    generator.manual_seed(int(seed))
    return generator


def generator_state(generator: Any) -> np.ndarray:
    return generator.get_state().numpy().copy()


def set_generator_state(generator: Any, state: np.ndarray) -> None:
    import torch

    generator.set_state(torch.from_numpy(np.ascontiguousarray(state, dtype=np.uint8).copy()))


# --- networks -----------------------------------------------------------------------------------


def _activation(name: str) -> Any:
    import torch.nn as nn

    makers = {"relu": nn.ReLU, "tanh": nn.Tanh, "leaky_relu": lambda: nn.LeakyReLU(0.2), "sigmoid": nn.Sigmoid}
    if name not in makers:
        raise ValueError(f"unknown activation {name!r}")
    return makers[name]()


def mlp(sizes: Sequence[int], activation: str, out_activation: str | None = None, *, dtype: Any = None,
        generator: Any = None, init: str = "xavier") -> Any:
    """Linear layers ``sizes[0] -> ... -> sizes[-1]`` with ``activation`` between them.

    With a ``generator`` the weights are initialised from it: ``init="xavier"`` (Glorot uniform
    weights, zero biases, as the original GoalGAN) or ``"uniform"`` (PyTorch's default
    U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights and biases).  Without one the weights are left
    uninitialised, for modules whose weights are loaded right after (:func:`load_module_state`).
    """
    import torch
    import torch.nn as nn

    dtype = dtype or torch.float32
    layers: list[Any] = []
    for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        linear = nn.utils.skip_init(nn.Linear, fan_in, fan_out, dtype=dtype)
        if generator is not None:
            _init_linear(linear, generator, init)
        layers.append(linear)
        last = i == len(sizes) - 2
        if not last:
            layers.append(_activation(activation))
        elif out_activation is not None:
            layers.append(_activation(out_activation))
    return nn.Sequential(*layers)


def _init_linear(linear: Any, generator: Any, init: str) -> None:
    import torch

    with torch.no_grad():
        fan_in = linear.weight.shape[1]
        if init == "xavier":
            torch.nn.init.xavier_uniform_(linear.weight, generator=generator)
            linear.bias.zero_()
        elif init == "uniform":
            bound = 1.0 / np.sqrt(fan_in) if fan_in > 0 else 0.0
            linear.weight.uniform_(-bound, bound, generator=generator)
            linear.bias.uniform_(-bound, bound, generator=generator)
        else:
            raise ValueError(f"unknown init {init!r}")


def linear_layers(state: Mapping[str, np.ndarray], prefix: str = "") -> list[tuple[np.ndarray, np.ndarray]]:
    """The (weight, bias) pairs of an :func:`mlp` in ``state`` (from :func:`module_state`), in order;
    ``prefix`` selects a sub-module (e.g. ``"3."`` for the fourth MLP of a ModuleList)."""
    indices = sorted({int(k[len(prefix):].split(".", 1)[0]) for k in state
                      if k.startswith(prefix) and k.endswith(".weight")})
    return [(np.asarray(state[f"{prefix}{i}.weight"]), np.asarray(state[f"{prefix}{i}.bias"])) for i in indices]


_NUMPY_ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "relu": lambda h: np.maximum(h, 0.0),
    "tanh": np.tanh,
    "leaky_relu": lambda h: np.where(h > 0, h, 0.2 * h),
    "sigmoid": lambda h: 1.0 / (1.0 + np.exp(-h)),
}


def numpy_mlp(layers: Sequence[tuple[np.ndarray, np.ndarray]], x: np.ndarray, activation: str,
              out_activation: str | None = None) -> np.ndarray:
    """An :func:`mlp` evaluated in numpy (in the weights' dtype) on the rows of ``x``."""
    h = np.asarray(x, dtype=layers[0][0].dtype)
    for i, (weight, bias) in enumerate(layers):
        h = h @ weight.T + bias
        if i < len(layers) - 1:
            h = _NUMPY_ACTIVATIONS[activation](h)
        elif out_activation is not None:
            h = _NUMPY_ACTIVATIONS[out_activation](h)
    return h


def module_state(module: Any) -> dict[str, np.ndarray]:
    """A module's parameters and buffers as numpy arrays (copies), by name."""
    return {name: tensor.detach().cpu().numpy().copy() for name, tensor in module.state_dict().items()}


def load_module_state(module: Any, state: Mapping[str, np.ndarray]) -> None:
    import torch

    module.load_state_dict({name: torch.from_numpy(np.array(value, copy=True)) for name, value in state.items()})


def optimizer_state(optimizer: Any) -> list[list[Any]]:
    """The per-parameter state of a torch optimiser: ``[[param index, {name: array}], ...]``.

    Hyperparameters (param_groups) are not stored: they are rebuilt from the teacher's own.
    """
    out = []
    for index, entries in sorted(optimizer.state_dict()["state"].items()):
        out.append([int(index), {k: _to_numpy(v) for k, v in sorted(entries.items())}])
    return out


def load_optimizer_state(optimizer: Any, state: Sequence[Sequence[Any]]) -> None:
    import torch

    restored = {int(index): {k: torch.from_numpy(np.array(v, copy=True)) if isinstance(v, np.ndarray) else v
                             for k, v in entries.items()} for index, entries in state}
    optimizer.load_state_dict({"state": restored, "param_groups": optimizer.state_dict()["param_groups"]})


def _to_numpy(value: Any) -> Any:
    import torch

    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy().copy()
    return value

"""Function-preserving widening of a trained MLP's hidden layers, for a fork that gives PPO a
wider network without starting over (``dexrl train TASK --fork RUN --set
actor_hidden_dims=(512,256)``).

Each hidden layer keeps its trained units first and gains new ones after them. A new unit's
incoming weights and bias are drawn as PyTorch's ``nn.Linear`` draws them (uniform in
±1/√fan_in); its outgoing weights, the columns of the next layer that read it, are zero. So
the widened network computes exactly what the trained one did, for any activation, and the
new units start learning from the first update: the gradient reaches their outgoing weights
at once (their activations are not zero), and their incoming weights once those have moved.
This is the zero-initialised variant of Net2Net's widening (Chen, Goodfellow and Shlens,
2016). Adam's moments are carried over the same way: the trained entries keep theirs and the
new ones start at zero, with the step count unchanged.

Written here because rsl_rl (and PyTorch) load a checkpoint only into a network of the same
shape; no well-kept library widens a trained network in place.
"""

from __future__ import annotations

import math
import re

import torch

LINEAR = re.compile(r"^(?P<prefix>(?:.*\.)?mlp)\.(?P<index>\d+)\.weight$")


def mlp_layers(state: dict[str, torch.Tensor]) -> list[str]:
    """The keys (without ``.weight``) of the linear layers of ``state``'s MLP, in order."""
    found = [(int(m["index"]), k[: -len(".weight")]) for k in state if (m := LINEAR.match(k))]
    return [k for _, k in sorted(found)]


def hidden_dims(state: dict[str, torch.Tensor]) -> tuple[int, ...]:
    """The hidden widths of ``state``'s MLP (every linear layer's output but the last)."""
    return tuple(int(state[k + ".weight"].shape[0]) for k in mlp_layers(state)[:-1])


def _embed(old: torch.Tensor, shape: tuple[int, ...]) -> torch.Tensor:
    """A zero tensor of ``shape`` with ``old`` in its leading block."""
    out = old.new_zeros(shape)
    out[tuple(slice(0, n) for n in old.shape)] = old
    return out


def widen(state: dict[str, torch.Tensor], dims: tuple[int, ...],
          generator: torch.Generator) -> dict[str, torch.Tensor]:  # fmt: skip
    """``state`` (a model's state dict) with its MLP's hidden layers widened to ``dims``.

    Only widening is allowed: the same number of hidden layers, none narrower. Everything
    that is not one of the MLP's linear layers (a normaliser, a recurrent layer before the
    MLP, the action noise) is kept as it is."""
    layers = mlp_layers(state)
    old = hidden_dims(state)
    dims = tuple(int(d) for d in dims)
    if len(dims) != len(old) or any(n < o for n, o in zip(dims, old, strict=True)):
        raise ValueError(f"hidden layers {old} can only be widened to as many layers, none "
                         f"narrower, got {dims}")  # fmt: skip
    out = dict(state)
    fan_in = int(state[layers[0] + ".weight"].shape[1])  # the MLP's input: unchanged
    for i, key in enumerate(layers):
        w, b = state[key + ".weight"], state[key + ".bias"]
        rows = dims[i] if i < len(dims) else int(w.shape[0])  # the output layer keeps its size
        new_w = _embed(w, (rows, fan_in))  # columns of new inputs (new units before): zero
        new_b = _embed(b, (rows,))
        if rows > w.shape[0]:  # new units: nn.Linear's draw from the trained inputs
            bound = 1.0 / math.sqrt(w.shape[1])
            extra = rows - w.shape[0]
            draw = torch.rand((extra, w.shape[1]), generator=generator, dtype=w.dtype)
            new_w[w.shape[0] :, : w.shape[1]] = (2 * draw - 1) * bound
            draw = torch.rand((extra,), generator=generator, dtype=b.dtype)
            new_b[b.shape[0] :] = (2 * draw - 1) * bound
        out[key + ".weight"], out[key + ".bias"] = new_w, new_b
        fan_in = rows
    return out


def carry_optimizer(opt: dict, before: list[torch.Tensor], after: list[torch.Tensor]) -> dict:
    """An Adam state dict for the parameters ``after`` (in the optimiser's order) from ``opt``,
    the state of ``before``: each moment embedded in its widened parameter's shape, zero in
    the new entries; the step counts kept. Refused if ``opt`` does not hold ``before``."""
    state = opt["state"]
    if len(before) != len(after) or (state and len(state) != len(before)):
        raise ValueError(f"the optimiser holds {len(state)} parameters, the model "
                         f"{len(before)}: its moments cannot be carried")  # fmt: skip
    new_state = {}
    for i, (b, a) in enumerate(zip(before, after, strict=True)):
        if i not in state:
            continue
        s = dict(state[i])
        for k in ("exp_avg", "exp_avg_sq"):
            if k in s:
                if tuple(s[k].shape) != tuple(b.shape):
                    raise ValueError(f"the optimiser's {k} of parameter {i} has shape "
                                     f"{tuple(s[k].shape)}, the model's {tuple(b.shape)}")  # fmt: skip
                s[k] = _embed(s[k], tuple(a.shape))
        new_state[i] = s
    return {**opt, "state": new_state}

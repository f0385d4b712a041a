"""Gaussian MLP policy as pure functions of an explicit parameter dict.

MAML needs the policy evaluated at adapted parameters theta'_i(theta) that carry a graph
back to theta, so parameters are a plain `dict[str, Tensor]` passed to every call rather
than state inside an `nn.Module`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch

Params = dict[str, torch.Tensor]
NumpyParams = dict[str, np.ndarray]

OBS_DIM = 39
ACTION_DIM = 4
MIN_LOG_STD = math.log(1e-6)


Reduction = Literal["sum", "mean"]  # over action dimensions; "mean": the authors' code


@dataclass(frozen=True)
class PolicyConfig:
    hidden_sizes: tuple[int, ...]
    output_tanh: bool = False
    log_prob_reduction: Reduction = "sum"
    obs_dim: int = OBS_DIM
    action_dim: int = ACTION_DIM


def init_params(config: PolicyConfig, seed: int, dtype: torch.dtype = torch.float32) -> Params:
    """Xavier-uniform weights, zero biases, log std 0."""
    generator = torch.Generator().manual_seed(seed)
    sizes = (config.obs_dim, *config.hidden_sizes, config.action_dim)
    params: Params = {}
    for layer, (fan_in, fan_out) in enumerate(itertools.pairwise(sizes)):
        bound = math.sqrt(6.0 / (fan_in + fan_out))
        weight = (torch.rand(fan_out, fan_in, generator=generator, dtype=dtype) * 2 - 1) * bound
        params[f"w{layer}"] = weight
        params[f"b{layer}"] = torch.zeros(fan_out, dtype=dtype)
    params["log_std"] = torch.zeros(config.action_dim, dtype=dtype)
    return params


def action_mean(config: PolicyConfig, params: Params, obs: torch.Tensor) -> torch.Tensor:
    n_layers = len(config.hidden_sizes) + 1
    x = obs
    for layer in range(n_layers):
        x = x @ params[f"w{layer}"].T + params[f"b{layer}"]
        if layer < n_layers - 1 or config.output_tanh:
            x = torch.tanh(x)
    return x


def log_std(params: Params) -> torch.Tensor:
    return params["log_std"].clamp(min=MIN_LOG_STD)


def reduce_action_dims(config: PolicyConfig, per_dim: torch.Tensor) -> torch.Tensor:
    """Sum (the exact density and KL) or mean (the authors' scale) over action dimensions."""
    return per_dim.sum(-1) if config.log_prob_reduction == "sum" else per_dim.mean(-1)


def gaussian_log_prob(
    config: PolicyConfig, mean: torch.Tensor, ls: torch.Tensor, actions: torch.Tensor
) -> torch.Tensor:
    """log N(a; mean, exp(ls)^2) of a diagonal Gaussian, reduced over action dimensions."""
    per_dim = -0.5 * ((actions - mean) / ls.exp()) ** 2 - ls - 0.5 * math.log(2 * math.pi)
    return reduce_action_dims(config, per_dim)


def log_prob(
    config: PolicyConfig, params: Params, obs: torch.Tensor, actions: torch.Tensor
) -> torch.Tensor:
    """log pi_theta(a|s), reduced over action dimensions."""
    return gaussian_log_prob(config, action_mean(config, params, obs), log_std(params), actions)


def gaussian_kl(
    config: PolicyConfig,
    mean_old: torch.Tensor,
    ls_old: torch.Tensor,
    mean_new: torch.Tensor,
    ls_new: torch.Tensor,
) -> torch.Tensor:
    """Per-state KL(N_old || N_new) of diagonal Gaussians, reduced over action dimensions as
    the log-probabilities are (summed: the exact KL; averaged: the authors' per-dimension
    scale)."""
    var_old, var_new = (2 * ls_old).exp(), (2 * ls_new).exp()
    per_dim = ls_new - ls_old + (var_old + (mean_old - mean_new) ** 2) / (2 * var_new) - 0.5
    return reduce_action_dims(config, per_dim)


def kl_divergence(
    config: PolicyConfig, old: Params, new: Params, obs: torch.Tensor
) -> torch.Tensor:
    """Per-state KL(pi_old || pi_new)."""
    mean_old, mean_new = action_mean(config, old, obs), action_mean(config, new, obs)
    return gaussian_kl(config, mean_old, log_std(old), mean_new, log_std(new))


def to_numpy(params: Params) -> NumpyParams:
    return {name: p.detach().cpu().numpy().copy() for name, p in params.items()}


def from_numpy(params: NumpyParams) -> Params:
    return {name: torch.from_numpy(np.asarray(p)) for name, p in params.items()}


def flat(tensors: Iterable[torch.Tensor]) -> torch.Tensor:
    """Tensors (parameters, their gradients) as one vector, in order."""
    return torch.cat([t.reshape(-1) for t in tensors])


def flatten(params: Params) -> torch.Tensor:
    return flat(params.values())


def unflatten(vector: torch.Tensor, like: Params) -> Params:
    out: Params = {}
    offset = 0
    for name, p in like.items():
        out[name] = vector[offset : offset + p.numel()].view_as(p)
        offset += p.numel()
    return out


def policy_file(config: PolicyConfig, params: NumpyParams, metadata: dict[str, Any]) -> bytes:
    """theta as a torch file that loads without this project (`torch.load(weights_only=True)`).

    {"state_dict": {name: tensor}, "policy": the architecture (hidden sizes, output tanh,
    log-prob reduction, obs/action dims, tanh hidden units, state-independent log std),
    **metadata}. docs/API.md shows a ten-line loader.
    """
    import io

    blob = {
        "state_dict": {name: torch.from_numpy(np.array(p)) for name, p in params.items()},
        "policy": {
            "hidden_sizes": list(config.hidden_sizes),
            "output_tanh": config.output_tanh,
            "log_prob_reduction": config.log_prob_reduction,
            "obs_dim": config.obs_dim,
            "action_dim": config.action_dim,
            "activation": "tanh",
            "min_log_std": MIN_LOG_STD,
        },
        **metadata,
    }
    buffer = io.BytesIO()
    torch.save(blob, buffer)
    return buffer.getvalue()


def read_policy_file(data: bytes) -> tuple[NumpyParams, dict[str, Any]]:
    """(theta, everything else) of a file written by `policy_file`."""
    import io

    blob = torch.load(io.BytesIO(data), weights_only=True)
    theta = {name: t.numpy() for name, t in blob.pop("state_dict").items()}
    return theta, blob

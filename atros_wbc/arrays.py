"""One array namespace for the environment's step path.

The native backend computes observations, rewards and terminations with NumPy arrays on the
host; the Warp backend computes the same functions on torch tensors that stay on the
simulator's device (``cuda:0`` or the CPU), so the step loop does not move the state through
the host. The step-path functions take their namespace from their inputs
(:func:`namespace`): NumPy itself for arrays (the native results are those of plain NumPy, to
the bit), the array-API view of torch (``array_api_compat``, in the ``warp`` extra) for
tensors. Module constants (joint masks, default pose, ...) meet tensors through
:func:`constant`, which keeps one device copy of each.
"""

from __future__ import annotations

from typing import Any

import numpy as np

Array = Any
"""A NumPy array or a torch tensor (the step path accepts either)."""


def is_tensor(value: object) -> bool:
    """``value`` is a torch tensor (checked without importing torch)."""
    return type(value).__module__.startswith("torch") and hasattr(value, "device")


def namespace(*arrays: object):
    """The array namespace of ``arrays``: :mod:`numpy` unless one of them is a torch tensor,
    then ``array_api_compat.torch`` (``ImportError`` naming the extra if it is missing)."""
    for value in arrays:
        if is_tensor(value):
            try:
                from array_api_compat import torch as xp
            except ImportError as exc:  # pragma: no cover - depends on the installation
                raise ImportError(
                    "the Warp backend's step path needs array-api-compat: "
                    "pip install 'atros-wbc[warp]'"
                ) from exc
            return xp
    return np


_DEVICE_COPIES: dict[tuple[int, str], tuple[np.ndarray, Array]] = {}


def constant(value: np.ndarray, like: Array) -> Array:
    """The module constant ``value`` (a NumPy array) in the namespace and on the device of
    ``like``: ``value`` itself for NumPy, one cached device copy per constant and device for
    tensors. Only for constants: the cache holds ``value`` (keyed by its identity) for good.
    ``TypeError`` if ``like`` is neither an array nor a tensor (a constant would otherwise
    meet a device tensor as a host array)."""
    if isinstance(like, np.ndarray):
        return value
    if not is_tensor(like):
        raise TypeError(f"constant(): like must be an array or a tensor, got {type(like).__name__}")
    import torch

    key = (id(value), str(like.device))
    hit = _DEVICE_COPIES.get(key)
    if hit is None or hit[0] is not value:
        hit = (value, torch.as_tensor(np.array(value), device=like.device))
        _DEVICE_COPIES[key] = hit
    return hit[1]


def like(host: np.ndarray, ref: Array) -> Array:
    """The host array ``host`` in the namespace and on the device of ``ref`` (copied to the
    device for tensors; ``host`` itself for NumPy)."""
    if not is_tensor(ref):
        return host
    import torch

    return torch.as_tensor(host, device=ref.device)


def to_host(value: Array) -> np.ndarray:
    """``value`` as a NumPy array (a device tensor is copied to the host)."""
    if is_tensor(value):
        return value.detach().cpu().numpy()
    return np.asarray(value)


def dot3(a: Array, b: Array) -> Array:
    """``sum_k a[..., k] b[..., k]`` over the last axis (``np.einsum`` on NumPy arrays, as
    the native step path always computed it)."""
    if is_tensor(a):
        import torch

        return torch.einsum("...k,...k->...", a, b)
    return np.einsum("...k,...k->...", a, b)


__all__ = ["Array", "constant", "dot3", "is_tensor", "like", "namespace", "to_host"]

"""What a built policy is set to, as plain data: the settings of its parts (MPPI, scorer,
replanning, warm start, subgoals), without weights or random state, so that two
configurations can be compared by the policies they build."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

# weights, random state and the episodes' own state; and ``walls``, a maze's layout as an
# array that the first caller fills in (the layout itself is described)
_SKIP = {"planner", "generator", "rng", "model", "step", "history", "envs", "_envs", "walls"}


def describe(obj: Any, depth: int = 0) -> Any:
    """``obj``'s plain settings: scalars as they are, small arrays as lists, parts as their
    class name and settings; tensors, modules and random state left out."""
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    if isinstance(obj, np.ndarray | np.generic):
        return np.asarray(obj).tolist() if np.asarray(obj).size <= 64 else f"array{obj.shape}"
    if isinstance(obj, list | tuple):
        return [describe(v, depth + 1) for v in obj] if len(obj) <= 64 else f"list[{len(obj)}]"
    if isinstance(obj, torch.Tensor | torch.nn.Module | torch.Generator | dict) or depth > 3:
        return type(obj).__name__
    attrs = getattr(obj, "__dict__", None)
    if attrs is None:
        return type(obj).__name__
    return {"class": type(obj).__name__,
            **{k: describe(v, depth + 1) for k, v in sorted(attrs.items())
               if k not in _SKIP and not k.startswith("__")}}

"""Released models: what a result needs to be shown again on any machine.

A training's checkpoint holds optimizer state, the raw weights and Lightning's callback
states, and it stays on the machine that trained it. A *release* keeps only what planning
reads: the EMA weights and the normalizer's buffers (the diffusion models), or the networks
a policy acts with (CQL / IQL), as a ``.safetensors`` file whose metadata is JSON (the
resolved config, the commit, the step). safetensors holds tensors and strings only, so a
release can never run code when loaded.

- ``release_checkpoint(src, dst)`` exports a checkpoint (diffusion or baseline).
- ``load_checkpoint_dict`` (``vdiff.checkpoints``) reads a release back in the shape
  of the checkpoint it came from, so every consumer (``vdiff eval``, ``vdiff plan``, the
  table) takes a release where it takes a checkpoint.
- ``write_index(folder)`` writes the folder's README: each file, its cell, its sha256.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from vdiff import markdown
from vdiff.atomic import atomic_path, existing_dir, write_text_atomic
from vdiff.checkpoints import (
    BASELINE_CHECKPOINT,
    BASELINE_FORMAT,
    DIFFUSION_FORMAT,
    RELEASES,
    SUFFIX,
    sha256,
)


def _plain_tensors(state: Mapping[str, torch.Tensor], prefix: str = "") -> dict[str, torch.Tensor]:
    # safetensors refuses views sharing storage; a contiguous copy per entry is always safe
    return {prefix + k: v.detach().to("cpu").contiguous().clone() for k, v in state.items()}


def _diffusion_release(ckpt: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """The weights planning uses (the EMA weights; ``planning_weights``) and the metadata
    planning needs; the raw weights and optimizer state stay behind."""
    from vdiff.checkpoints import planning_weights

    meta = dict(ckpt["vdiff"])
    meta.update(format=DIFFUSION_FORMAT, global_step=ckpt.get("global_step"))
    timer = next((s for k, s in ckpt.get("callbacks", {}).items() if k.startswith("Timer")), None)
    if timer and "time_elapsed" in timer:
        meta["train_seconds"] = round(float(timer["time_elapsed"].get("train", 0.0)), 1)
    return _plain_tensors(planning_weights(ckpt)), meta


#: d3rlpy module names a policy acts with; critics, value functions and optimizers stay out.
_POLICY_MODULES = ("policy",)


def _baseline_release(ckpt: Mapping[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    tensors: dict[str, torch.Tensor] = {}
    for name in _POLICY_MODULES:
        if name not in ckpt["states"]:
            raise ValueError(f"baseline checkpoint has no {name!r} module "
                             f"(has {sorted(ckpt['states'])})")
        tensors.update(_plain_tensors(ckpt["states"][name], prefix=f"{name}."))
    meta = {k: ckpt[k] for k in ("algo", "step", "target_steps", "elapsed_s", "config",
                                 "identity", "commit") if k in ckpt}
    meta["format"] = BASELINE_FORMAT
    return tensors, meta


def release_checkpoint(src: str | Path, dst: str | Path) -> dict[str, Any]:
    """Export the checkpoint ``src`` to the release ``dst`` (atomically); returns its metadata
    with ``sha256`` and ``bytes``."""
    from safetensors.torch import save_file

    from vdiff.checkpoints import load_checkpoint_dict

    ckpt = load_checkpoint_dict(src)
    if "vdiff" in ckpt and "state_dict" in ckpt:
        tensors, meta = _diffusion_release(ckpt)
    elif ckpt.get("format") == BASELINE_CHECKPOINT:
        tensors, meta = _baseline_release(ckpt)
    else:
        raise ValueError(f"{src}: neither a vdiff training nor a baseline checkpoint")
    dst = Path(dst)
    with atomic_path(dst) as tmp:
        save_file(tensors, str(tmp), metadata={"vdiff": json.dumps(meta, sort_keys=True)})
    return {**meta, "sha256": sha256(dst), "bytes": dst.stat().st_size}


def write_index(root: str | Path = RELEASES) -> Path:
    """``<root>/README.md``: every release under ``root``, its cell, step, size and sha256.
    Refused, in one line, for a folder that is missing (never made here), holds no release,
    or whose README.md is some other page (``vdiff release --index .`` must not replace the
    repository's README)."""
    root = Path(root)
    out = root / "README.md"
    existing_dir(root, "index")
    if not any(root.rglob(f"*{SUFFIX}")):
        raise ValueError(f"index {root}: holds no release (*{SUFFIX})")
    if out.is_file() and not out.read_text(errors="replace").startswith(INDEX_TITLE):
        raise ValueError(f"index {out}: not a release index (it does not begin with "
                         f"{INDEX_TITLE!r}); left as it is")
    write_text_atomic(out, index_text(root))
    return out


#: The first line of a release index (a README.md that is anything else is never overwritten).
INDEX_TITLE = "# Released models"


def index_text(root: str | Path = RELEASES) -> str:
    """The text of ``write_index``'s README for the releases under ``root`` now."""
    root = Path(root)
    rows = []
    total = 0
    for path in sorted(root.rglob(f"*{SUFFIX}")):
        rel = path.relative_to(root)
        parts = rel.parts  # budget / maze / column / seedK.safetensors
        meta = read_meta(path)
        step = meta.get("global_step", meta.get("step", meta.get("train_steps")))
        size = path.stat().st_size
        total += size
        cell = " / ".join(parts[:-1]) + f" / {path.stem}" if len(parts) == 4 else str(rel)
        rows.append([f"[{rel}]({rel})", cell, step, f"{size / 1e6:.2f}", str(meta.get("commit", ""))[:12],
                     f"`{sha256(path)}`"])
    text = "\n".join([
        INDEX_TITLE,
        "",
        "The final EMA weights, normalizer and resolved config of every trained cell of the "
        "table (diffusion models), the policy network of CQL / IQL, and the learned "
        "scorer's dynamics model of each maze (`<maze>/dynamics/`, trained on the dataset "
        "alone; its held-out errors in the `.metrics.json` beside it), as safetensors "
        "(tensors and a JSON metadata string: nothing in them can run code). Optimizer state "
        "and raw weights are not kept. `vdiff eval FILE` takes one like a checkpoint; "
        "`vdiff reproduce-table --from-released` re-evaluates all of them against the "
        "committed records (docs/usage.md).",
        "",
        "Made by `vdiff reproduce-table` when a cell finishes, or by "
        "`vdiff release CHECKPOINT OUT`; this page by `vdiff release --index`.",
        "",
        *markdown.table(["file", "budget / maze / column / seed", "step", "MB", "commit", "sha256"], rows),
        "",
        f"{len(rows)} files, {total / 1e6:.1f} MB in all.",
        "",
        "Size: a diffusion release is 4.0 MB (the `cpu` U-Net's float32 EMA weights), so the "
        "full table (27 diffusion cells, 3 mazes x 3 seeds x 3 trained models) needs about "
        "108 MB before the baselines' and the dynamics models' ~7 MB, over the ~100 MB this "
        "folder was meant to hold. The weights stay float32 on purpose: a record re-evaluates "
        "exactly from its release only with the weights it was evaluated with, and storing "
        "bfloat16 (half the size) would mean re-evaluating every record from rounded weights.",
        "",
    ])
    return text


def read_meta(path: str | Path) -> dict[str, Any]:
    """A release's metadata without loading its tensors (readable, nothing more: the index
    is written from it; loading a release checks it, ``checkpoints.check_release``)."""
    from vdiff.checkpoints import release_meta

    return release_meta(path)

"""Reading checkpoints and released models as data, without Lightning: what planning,
evaluation and the baselines load. (Writing them is the trainers' job: Lightning's
checkpoints through ``vdiff.training.checkpoint``, releases through ``vdiff.release``.)"""

from __future__ import annotations

import hashlib
import json
import re
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

SUFFIX = ".safetensors"  # a released model (vdiff.release)
DIFFUSION_FORMAT = "vdiff-release-diffusion/1"
BASELINE_FORMAT = "vdiff-release-baseline/1"
BASELINE_CHECKPOINT = "vdiff-baseline/1"  # a CQL / IQL training checkpoint (vdiff.baselines)
DYNAMICS_FORMAT = "vdiff-dynamics"  # a learned scorer's dynamics model (vdiff.dynamics.io)


def sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()

#: Where the table's releases live: ``<RELEASES>/<budget>/<maze>/<column>/seed<k>.safetensors``.
RELEASES = Path("releases")


def release_path(budget: str, maze: str, column: str, seed: int,
                 root: str | Path = RELEASES) -> Path:
    return Path(root) / budget / maze / column / f"seed{seed}{SUFFIX}"


def dynamics_release(budget: str, maze: str, root: str | Path = RELEASES) -> Path:
    """The released dynamics model of the learned scorer on ``maze`` (one per maze and
    budget: it depends on the dataset only, not on a training seed)."""
    return release_path(budget, maze, "dynamics", 0, root)


def is_release(path: str | Path) -> bool:
    return str(path).endswith(SUFFIX)


def load_checkpoint_dict(path, map_location="cpu") -> dict[str, Any]:
    """``torch.load(weights_only=True)``: a checkpoint is data, never code. A released model
    (``.safetensors``, ``vdiff.release``) is read back in its checkpoint's shape."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint")
    if is_release(path):
        return read_release(path, map_location=map_location)
    try:
        with warnings.catch_warnings():  # torch's pickle-protocol warning: a second line
            warnings.simplefilter("ignore")
            return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # unpickling errors of every kind: name the file
        raise ValueError(f"{path}: {_unloadable(path, err)}") from None


def _unloadable(path: Path, err: Exception) -> str:
    """Why ``torch.load`` refused ``path``, in words that never repeat torch's advice to
    load it with weights_only=False: for a file vdiff refuses that is the unsafe step."""
    text = str(err)
    blocked = re.search(r"Unsupported global: GLOBAL ([\w.]+)", text)
    if blocked:
        return (f"holds objects vdiff does not load (a checkpoint is data only; blocked "
                f"global: {blocked.group(1)})")
    if _is_safetensors(path):
        return f"a release (safetensors) under a checkpoint's name: name it *{SUFFIX}"
    reason = re.search(r"WeightsUnpickler error:\s*(\S[^\n]*)", text)
    if reason:
        text = reason.group(1)
    elif "weights_only" in text:
        text = ""
    first = text.strip().splitlines()[0] if text.strip() else ""
    return (f"not a loadable vdiff checkpoint (truncated, or not a PyTorch checkpoint: "
            f"{err.__class__.__name__}{': ' + first if first else ''})")


def _head(path: Path, size: int = 16) -> bytes:
    with open(path, "rb") as fh:
        return fh.read(size)


def _is_safetensors(path: Path) -> bool:
    """Whether ``path`` begins as safetensors does: an 8-byte header length, then JSON."""
    head = _head(path)
    return len(head) > 8 and head[8:9] == b"{"


def planning_weights(ckpt: dict) -> dict:
    """The weights a checkpoint plans with: the EMA weights (Lightning's EMA callback stores
    them as ``state_dict``; the raw training weights sit in ``current_model_state``), or
    the raw weights when the average was never updated (a checkpoint from before
    ``train.ema_start``): checkpoints written before the EMA followed the live weights
    hold the untrained initial weights there."""
    never_averaged = int(ckpt.get("averaging_state", {}).get("n_averaged", 1)) == 0
    if never_averaged and "current_model_state" in ckpt:
        return ckpt["current_model_state"]
    return ckpt["state_dict"]


def read_release(path: str | Path, map_location: str = "cpu",
                 expect: Callable[[dict[str, Any]], str | None] | None = None) -> dict[str, Any]:
    """A release in the shape of the checkpoint it was made from: ``{"state_dict", "vdiff",
    "global_step"}`` for a diffusion model, ``{"format", "states", "config", ...}`` (the
    policy's modules only, ``released=True``) for a baseline. Checked first
    (``check_release``): one line naming the file when it is not what it claims."""
    path = Path(path)
    meta = check_release(path, expect)
    tensors = _safetensors(path, map_location,
                           lambda fh: {k: fh.get_tensor(k) for k in fh.keys()})  # noqa: SIM118
    if meta["format"] == DIFFUSION_FORMAT:
        return {"state_dict": tensors, "vdiff": meta, "global_step": meta.get("global_step"),
                "released": True}
    states: dict[str, dict[str, torch.Tensor]] = {}
    for key, value in tensors.items():
        module, _, name = key.partition(".")
        states.setdefault(module, {})[name] = value
    return {**meta, "format": BASELINE_CHECKPOINT, "states": states, "released": True}


#: The formats of a release's metadata, and of a learned scorer's dynamics model (``vdiff.dynamics.io``).
RELEASE_FORMATS = (DIFFUSION_FORMAT, BASELINE_FORMAT, DYNAMICS_FORMAT)


def check_release(path: str | Path,
                  expect: Callable[[dict[str, Any]], str | None] | None = None,
                  formats: tuple[str, ...] = RELEASE_FORMATS,
                  what: str = "vdiff release") -> dict[str, Any]:
    """A release's metadata, once it is known to be what it claims: a readable safetensors
    file, of a known ``format``, whose sha256 is the one its folder's index
    (``<root>/README.md``, ``vdiff.release.write_index``) lists for it, and (``expect``:
    what differs from the model asked for, or None) of the maze and network asked for.
    Otherwise ValueError, one line naming the file, before any work."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such release")
    meta = release_meta(path)
    if meta.get("format") not in formats:
        raise ValueError(f"{path}: not a {what} (format {meta.get('format')!r})")
    listed = indexed_sha256(path)
    if listed is not None:
        index, want = listed
        got = sha256(path)
        if got != want:
            raise ValueError(f"{path}: its sha256 {got[:12]}... is not the {want[:12]}... "
                             f"{index} lists for it (changed since it was released): refused")
    if expect is not None and (why := expect(meta)):
        raise ValueError(f"{path}: {why}: refused")
    return meta


def release_meta(path: str | Path) -> dict[str, Any]:
    """A release's JSON metadata without its tensors (nothing checked beyond readability;
    {} when it has none)."""
    path = Path(path)
    raw = _safetensors(path, "cpu", lambda fh: (fh.metadata() or {}).get("vdiff"))
    try:
        meta = json.loads(raw) if raw is not None else {}
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not a vdiff release (its metadata is not JSON: {err})") from None
    return meta if isinstance(meta, dict) else {}


def _safetensors(path: Path, device: str, read: Callable[[Any], Any]) -> Any:
    """``read(handle)`` of the safetensors file ``path``; one line naming it when it is not one."""
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), framework="pt", device=str(device)) as fh:
            return read(fh)
    except (SafetensorError, OSError, ValueError) as err:
        what = ("a PyTorch checkpoint under a release's name" if _head(path).startswith(b"PK")
                else "truncated, or another kind of file")
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ValueError(f"{path}: not a readable safetensors file ({what}: {first})") from None


#: A row of a release index: ``| [rel](rel) | ... | `sha256` |``.
_INDEX_ROW = re.compile(r"^\| \[(?P<rel>[^\]]+)\]\([^)]*\) \|.*\| `(?P<sha>[0-9a-f]{64})` \|\s*$")


def indexed_sha256(path: str | Path) -> tuple[Path, str] | None:
    """(index, sha256) when a release index (``README.md`` of a folder above ``path``) lists
    ``path``, else None (a release not indexed yet)."""
    path = Path(path).resolve()
    for root in path.parents:
        index = root / "README.md"
        if not index.is_file():
            continue
        rel = str(path.relative_to(root))
        for line in index.read_text(errors="replace").splitlines():
            row = _INDEX_ROW.match(line)
            if row and row.group("rel") == rel:
                return index, row.group("sha")
    return None

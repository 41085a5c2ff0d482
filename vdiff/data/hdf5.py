"""Maze2D dataset files in D4RL's HDF5 layout: writing ours, reading ours and D4RL's,
validating both (Minari's episodes are ``minari.py``'s).

Every reader returns one flat stream in D4RL's qpos frame (see ``vdiff.envs.maps``)::

    observations [N, 4] float32   x, y, vx, vy
    actions      [N, 2] float32
    rewards      [N]    float32   sparse: ||xy - fixed goal|| <= 0.5 (D4RL's relabelled reward)
    terminals    [N]    bool      always False in Maze2D (no terminal states)
    timeouts     [N]    bool      D4RL's meaning: the random navigation goal was reached here
                                  (or its max_episode_steps budget ran out)
    resets       [N]    bool      last row before a physical discontinuity (Minari episodes
                                  recorded across an env reset; never in D4RL or our files)
    goals        [N, 2] float32   the navigation goal the expert was steering to

Our files use D4RL's HDF5 layout (``LAYOUT``) plus root attributes: ``env_id``, ``maze``,
``seed``, ``steps``, ``vdiff_version``, ``content_sha256`` (over the arrays, checked on
load) and the generation settings. A file is written to a temporary name next to the target
and ``os.replace``d, so an interrupted run never leaves a complete-looking file (the next
generation of the same file removes a killed run's: ``remove_stale_partials``). Files carry
no timestamps, so the same seed gives the same bytes.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from vdiff.atomic import atomic_path, remove_stale, temporary_name
from vdiff.data.errors import DatasetError, check_kind

log = logging.getLogger("vdiff.data")

#: D4RL's maze2d layout: key -> (dtype, per-row shape).
LAYOUT: dict[str, tuple[np.dtype, tuple[int, ...]]] = {
    "observations": (np.dtype(np.float32), (4,)),
    "actions": (np.dtype(np.float32), (2,)),
    "rewards": (np.dtype(np.float32), ()),
    "terminals": (np.dtype(np.bool_), ()),
    "timeouts": (np.dtype(np.bool_), ()),
    "infos/goal": (np.dtype(np.float32), (2,)),
    "infos/qpos": (np.dtype(np.float32), (2,)),
    "infos/qvel": (np.dtype(np.float32), (2,)),
}
#: Keys a foreign D4RL file must have; D4RL's own generation script writes no ``timeouts``
#: (it puts its goal-reached flags in ``terminals``), the hosted files do.
D4RL_REQUIRED = ("observations", "actions", "rewards", "terminals", "infos/goal")
#: Bumped when our layout or attribute meaning changes.
FORMAT_VERSION = 1
HASH_ATTR = "content_sha256"
PARTIAL = ".partial"  # suffix of a dataset being written (atomic_path)
_COMPRESSION: dict[str, Any] = {"compression": "gzip", "compression_opts": 4, "shuffle": True}


# --------------------------------------------------------------------------- hashing


def content_hash(arrays: Mapping[str, np.ndarray]) -> str:
    """SHA-256 over the ``LAYOUT`` arrays (name, dtype, shape and bytes, in sorted key
    order): detects any change to the data, independent of HDF5 chunking or compression."""
    digest = hashlib.sha256()
    for key in sorted(LAYOUT):
        arr = np.ascontiguousarray(arrays[key])
        digest.update(f"{key}|{arr.dtype.str}|{arr.shape}|".encode())
        digest.update(memoryview(arr).cast("B"))
    return digest.hexdigest()


# --------------------------------------------------------------------------- writing


def _check_layout(arrays: Mapping[str, np.ndarray]) -> int:
    """Row count of arrays that match ``LAYOUT`` exactly; ValueError otherwise (a bug in the
    caller, not a bad file)."""
    n = None
    for key, (dtype, shape) in LAYOUT.items():
        if key not in arrays:
            raise ValueError(f"write_dataset: missing array {key!r}")
        arr = arrays[key]
        if arr.dtype != dtype or arr.shape[1:] != shape:
            raise ValueError(f"write_dataset: {key} is {arr.dtype}{arr.shape}, want {dtype}[N, {shape}]")
        n = arr.shape[0] if n is None else n
        if arr.shape[0] != n:
            raise ValueError(f"write_dataset: {key} has {arr.shape[0]} rows, others {n}")
    return int(n or 0)


def partial_path(path: Path, pid: int | None = None) -> Path:
    """Where ``write_dataset`` writes ``path`` before renaming it into place:
    ``.<name>.<writer's pid>.partial``, beside it."""
    return temporary_name(path, PARTIAL, pid)


def remove_stale_partials(path: str | Path) -> list[Path]:
    """Remove the ``partial_path`` files of ``path`` that a killed writer left (a writer
    still running keeps its file); returns them."""
    removed = remove_stale(path, PARTIAL)
    for tmp in removed:
        log.info("removed %s, left by a writer that was killed", tmp)
    return removed


def write_dataset(path: str | Path, arrays: Mapping[str, np.ndarray],
                  attrs: Mapping[str, Any] | None = None, compress: bool = True) -> Path:
    """Write ``arrays`` (``LAYOUT`` keys, exact dtypes) and ``attrs`` atomically to ``path``.

    The content hash is added to the attributes. Returns the final path.
    """
    from vdiff import __version__

    n = _check_layout(arrays)
    meta = {"format_version": FORMAT_VERSION, "vdiff_version": __version__, "steps": n,
            **(attrs or {}), HASH_ATTR: content_hash(arrays)}
    # the suffix is not .hdf5, so a killed run's leftover never looks like a dataset
    with atomic_path(path, PARTIAL) as tmp:
        with h5py.File(tmp, "w") as f:
            for key in LAYOUT:
                # track_times=False: HDF5 would otherwise stamp each object with its
                # creation time and two identical runs would differ in bytes.
                f.create_dataset(key, data=arrays[key], track_times=False,
                                 **(_COMPRESSION if compress else {}))
            for key in sorted(meta):
                f.attrs[key] = meta[key]
    return Path(path)


# --------------------------------------------------------------------------- reading


def _open(path: Path) -> h5py.File:
    if not path.exists():
        raise DatasetError(path, "no such file")
    try:
        return h5py.File(path, "r")
    except OSError as err:
        raise DatasetError(path, f"not a readable HDF5 file ({err})") from None


def _read(f: h5py.File, path: Path, key: str) -> np.ndarray:
    if key not in f or not isinstance(f[key], h5py.Dataset):
        raise DatasetError(path, f"missing key {key!r}")
    try:
        return f[key][()]
    except (OSError, ValueError, KeyError) as err:
        raise DatasetError(path, f"cannot read {key!r}, the file is damaged ({err})") from None


def _check_shape(path: Path, key: str, arr: np.ndarray, n: int, row_shape: tuple[int, ...]) -> None:
    if arr.shape != (n, *row_shape):
        want = f"[{n}{''.join(f', {d}' for d in row_shape)}]"
        raise DatasetError(path, f"{key!r} has shape {list(arr.shape)}, expected {want}")


def _check_finite(path: Path, data: Mapping[str, np.ndarray]) -> None:
    for key in ("observations", "actions", "rewards", "goals"):
        bad = ~np.isfinite(data[key])
        if bad.any():
            row = int(np.argwhere(bad)[0][0])
            raise DatasetError(path, f"{key!r} contains {int(bad.sum())} NaN/inf values (first at row {row})")


def _attr(value: Any) -> Any:
    """h5py returns bytes / numpy scalars for attributes; give plain Python values."""
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


def read_attrs(path: str | Path) -> dict[str, Any]:
    """Root attributes of an HDF5 dataset (empty for D4RL's files, which have none)."""
    path = Path(path)
    with _open(path) as f:
        return {k: _attr(v) for k, v in f.attrs.items()}


def _load_d4rl_layout(path: Path, f: h5py.File) -> dict[str, np.ndarray]:
    """Ours (hash checked) or D4RL's maze2d file (same layout, no hash)."""
    ours = HASH_ATTR in f.attrs
    if "vdiff_version" in f.attrs and not ours:
        raise DatasetError(path, f"written by vdiff but has no {HASH_ATTR!r} attribute: it was altered")
    keys = list(LAYOUT) if ours else [*D4RL_REQUIRED, *[k for k in LAYOUT if k not in D4RL_REQUIRED and k in f]]
    raw = {key: _read(f, path, key) for key in keys}
    n = raw["observations"].shape[0] if raw["observations"].ndim else 0
    if n == 0:
        raise DatasetError(path, "the stream is empty")
    for key, arr in raw.items():
        _check_shape(path, key, arr, n, LAYOUT[key][1])
        check_kind(path, key, arr)
    if ours:
        stored = _attr(f.attrs[HASH_ATTR])
        actual = content_hash({k: np.asarray(raw[k], dtype=LAYOUT[k][0]) for k in LAYOUT})
        if actual != stored:
            raise DatasetError(path, f"content hash mismatch (stored {stored[:12]}..., data {actual[:12]}...): "
                               "the file was modified or damaged; regenerate it")
    terminals = raw["terminals"].astype(bool)
    if "timeouts" in raw:
        timeouts = raw["timeouts"].astype(bool)
    else:
        # D4RL's script stores its goal-reached flags as `terminals`; maze2d has no
        # terminal states, so they are timeouts in the hosted files' sense.
        timeouts, terminals = terminals, np.zeros(n, dtype=bool)
    return {
        "observations": raw["observations"].astype(np.float32),
        "actions": raw["actions"].astype(np.float32),
        "rewards": raw["rewards"].astype(np.float32),
        "terminals": terminals,
        "timeouts": timeouts,
        "resets": np.zeros(n, dtype=bool),
        "goals": raw["infos/goal"].astype(np.float32),
    }

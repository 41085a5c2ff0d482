"""Dataset files: atomic writes, round trips, rejection of damaged files, D4RL and Minari
files, default paths."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from vdiff.data import io
from vdiff.data.io import (
    HASH_ATTR,
    LAYOUT,
    DatasetError,
    default_dataset_path,
    ensure_dataset,
    infer_maze,
    load_dataset,
    read_attrs,
    write_dataset,
)


def _write(tmp_path: Path, layout: dict, name: str = "ours.hdf5") -> Path:
    return write_dataset(tmp_path / name, layout, {"maze": "umaze", "seed": 0})


def test_round_trip_and_metadata(tmp_path: Path, layout: dict) -> None:
    path = _write(tmp_path, layout)
    data = load_dataset(path)
    np.testing.assert_array_equal(data["observations"], layout["observations"])
    np.testing.assert_array_equal(data["actions"], layout["actions"])
    np.testing.assert_array_equal(data["goals"], layout["infos/goal"])
    np.testing.assert_array_equal(data["timeouts"], layout["timeouts"])
    assert not data["resets"].any() and not data["terminals"].any()
    attrs = read_attrs(path)
    assert attrs["steps"] == 600 and attrs["maze"] == "umaze" and len(attrs[HASH_ATTR]) == 64
    assert "vdiff_version" in attrs and infer_maze(path) == "umaze"
    assert [p.name for p in tmp_path.iterdir()] == ["ours.hdf5"]  # no temporary left


def test_interrupted_write_leaves_nothing(tmp_path: Path, layout: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = {"n": 0}
    original = h5py.Group.create_dataset

    def failing(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt  # as if the user pressed Ctrl-C mid-write
        return original(self, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing)
    with pytest.raises(KeyboardInterrupt):
        _write(tmp_path, layout)
    assert list(tmp_path.iterdir()) == []


def _corrupt(path: Path, fn) -> None:
    with h5py.File(path, "a") as f:
        fn(f)


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda f: f.__delitem__("timeouts"), "missing key 'timeouts'"),
        (lambda f: f.__delitem__("infos/goal"), "missing key 'infos/goal'"),
        (lambda f: (f.__delitem__("actions"), f.create_dataset("actions", data=np.zeros((600, 3), np.float32))),
         r"'actions' has shape \[600, 3\], expected \[600, 2\]"),
        (lambda f: (f.__delitem__("rewards"), f.create_dataset("rewards", data=np.zeros(599, np.float32))),
         r"'rewards' has shape \[599\], expected \[600\]"),
        (lambda f: f["observations"].__setitem__((5, 1), np.float32(0.125)), "content hash mismatch"),
        (lambda f: f.attrs.__delitem__(HASH_ATTR), "has no 'content_sha256' attribute"),
    ],
    ids=["missing-timeouts", "missing-goal", "wrong-action-dim", "wrong-length", "tampered-value",
         "hash-removed"],
)
def test_damaged_file_is_rejected(tmp_path: Path, layout: dict, damage, message: str) -> None:
    path = _write(tmp_path, layout)
    _corrupt(path, damage)
    with pytest.raises(DatasetError, match=message) as err:
        load_dataset(path)
    assert str(path) in str(err.value)


def test_nan_is_rejected_even_without_hash(tmp_path: Path, layout: dict) -> None:
    layout["observations"][17, 2] = np.nan
    path = _write(tmp_path, layout)  # the hash matches: the NaN check must catch it
    with pytest.raises(DatasetError, match=r"'observations' contains 1 NaN/inf values \(first at row 17\)"):
        load_dataset(path)


def test_tampered_bytes_are_rejected(tmp_path: Path, layout: dict) -> None:
    path = write_dataset(tmp_path / "raw.hdf5", layout, compress=False)
    blob = bytearray(path.read_bytes())
    at = blob.find(layout["actions"].tobytes()[:64])  # inside the raw actions data
    assert at > 0
    blob[at + 10] ^= 0xFF
    path.write_bytes(bytes(blob))
    with pytest.raises(DatasetError, match="content hash mismatch"):
        load_dataset(path)


def test_not_hdf5_and_missing_file(tmp_path: Path) -> None:
    junk = tmp_path / "junk.hdf5"
    junk.write_bytes(b"not an hdf5 file" * 10)
    with pytest.raises(DatasetError, match="not a readable HDF5 file"):
        load_dataset(junk)
    with pytest.raises(DatasetError, match="no such file"):
        load_dataset(tmp_path / "absent.hdf5")


def _d4rl_file(path: Path, layout: dict, with_timeouts: bool = True) -> Path:
    """A file as D4RL hosts it (no attributes, gzip) or as its script writes it (no
    timeouts; the goal-reached flags in terminals)."""
    with h5py.File(path, "w") as f:
        for key in LAYOUT:
            if key == "timeouts" and not with_timeouts:
                continue
            data = layout["timeouts"] if key == "terminals" and not with_timeouts else layout[key]
            f.create_dataset(key, data=data, compression="gzip")
    return path


def test_d4rl_hosted_and_script_files(tmp_path: Path, layout: dict) -> None:
    hosted = load_dataset(_d4rl_file(tmp_path / "maze2d-umaze-v1.hdf5", layout))
    np.testing.assert_array_equal(hosted["timeouts"], layout["timeouts"])
    script = load_dataset(_d4rl_file(tmp_path / "script.hdf5", layout, with_timeouts=False))
    np.testing.assert_array_equal(script["timeouts"], layout["timeouts"])
    assert not script["terminals"].any()
    assert infer_maze(tmp_path / "maze2d-umaze-v1.hdf5") == "umaze"


def test_d4rl_file_with_nan_or_missing_key(tmp_path: Path, layout: dict) -> None:
    layout["actions"][3, 0] = np.nan
    with pytest.raises(DatasetError, match="'actions' contains 1 NaN"):
        load_dataset(_d4rl_file(tmp_path / "nan.hdf5", layout))
    path = _d4rl_file(tmp_path / "nokey.hdf5", layout)
    _corrupt(path, lambda f: f.__delitem__("rewards"))
    with pytest.raises(DatasetError, match="missing key 'rewards'"):
        load_dataset(path)


@pytest.mark.parametrize("key, cast, message", [
    ("observations", lambda a: np.rint(a).astype(np.int64), "'observations' holds int64 values, expected floating"),
    ("actions", lambda a: a > 0, "'actions' holds bool values, expected floating"),
    ("timeouts", lambda a: a.astype(np.float32), "'timeouts' holds float32 values, expected flags"),
    ("terminals", lambda a: np.full(a.shape, 2, np.int8), "'terminals' holds int8 values, expected flags"),
])
def test_d4rl_file_of_wrong_types_is_rejected(tmp_path: Path, layout: dict, key, cast, message) -> None:
    layout[key] = cast(layout[key])
    with pytest.raises(DatasetError, match=message):
        load_dataset(_d4rl_file(tmp_path / "maze2d-umaze-v1.hdf5", layout))


def test_d4rl_file_with_integer_flags_loads(tmp_path: Path, layout: dict) -> None:
    layout["timeouts"] = layout["timeouts"].astype(np.uint8)  # 0/1 flags stored as integers
    data = load_dataset(_d4rl_file(tmp_path / "maze2d-umaze-v1.hdf5", layout))
    assert data["timeouts"].dtype == bool and data["timeouts"].sum() == layout["timeouts"].sum() > 0


# ------------------------------------------------------------------------------ Minari


def _minari_dataset(root: Path, stream: dict, episode_ends: list[int], jump_after: int | None = None) -> Path:
    """Write ``stream`` (D4RL frame) as Minari's pointmaze storage: episode k holds
    observations [T+1] (its last one is episode k+1's first), in gymnasium-robotics' frame."""
    from vdiff.envs.frame import MazeFrame
    from vdiff.envs.maps import get_maze

    frame = MazeFrame.for_spec(get_maze("umaze"))
    obs = np.concatenate([frame.pos_to_sim(stream["observations"][:, :2]),
                          frame.vec_to_sim(stream["observations"][:, 2:])], axis=1)
    goal = frame.pos_to_sim(stream["goals"])
    act = frame.vec_to_sim(stream["actions"])
    folder = root / "D4RL" / "pointmaze" / "umaze-v2" / "data"
    folder.mkdir(parents=True)
    with h5py.File(folder / "main_data.hdf5", "w") as f:
        start = 0
        for k, stop in enumerate(episode_ends):
            g = f.create_group(f"episode_{k}")
            last = stop + 1 if k < len(episode_ends) - 1 else stop
            ep_obs = obs[start:last].copy()
            if k == jump_after:
                ep_obs[-1, 0] += 1.0  # the next episode does not start where this one ended
            g.create_dataset("observations/observation", data=ep_obs)
            g.create_dataset("observations/desired_goal", data=goal[start:last])
            g.create_dataset("observations/achieved_goal", data=ep_obs[:, :2])
            t = last - start - 1
            g.create_dataset("actions", data=act[start:start + t])
            g.create_dataset("rewards", data=np.zeros(t))
            g.create_dataset("terminations", data=np.zeros(t, bool))
            g.create_dataset("truncations", data=np.arange(t) == t - 1)
            start = stop
    return folder.parent


def test_minari_dataset_converts_to_d4rl_frame(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(0)
    n = 301
    stream = {"observations": np.concatenate([rng.uniform(0.5, 3.2, (n, 2)), rng.uniform(-5, 5, (n, 2))], axis=1),
              "actions": rng.uniform(-1, 1, (n, 2)), "goals": rng.uniform(0.5, 3.2, (n, 2))}
    ends = [80, 200, 301]
    _minari_dataset(tmp_path, stream, ends, jump_after=1)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    data = load_dataset("D4RL/pointmaze/umaze-v2")  # by dataset id, as minari names it
    assert data["observations"].shape == (300, 4)  # the final observation has no action
    np.testing.assert_allclose(data["observations"], stream["observations"][:300], atol=1e-5)
    np.testing.assert_allclose(data["actions"], stream["actions"][:300], atol=1e-6)
    np.testing.assert_allclose(data["goals"], stream["goals"][:300], atol=1e-5)
    np.testing.assert_array_equal(np.flatnonzero(data["timeouts"]), [79, 199, 299])
    np.testing.assert_array_equal(np.flatnonzero(data["resets"]), [199])  # only the real jump


def _minari_written_by_minari(root: Path, stream: dict, episode_ends: list[int], fmt: str) -> None:
    """``stream`` written by Minari's own writer (``create_dataset_from_buffers``) in storage
    format ``fmt``, as ``D4RL/pointmaze/umaze-v2`` under ``root``; the same episodes as
    ``_minari_dataset`` writes by hand."""
    minari = pytest.importorskip("minari")
    from gymnasium import spaces
    from minari.data_collector import EpisodeBuffer

    from vdiff.envs.frame import MazeFrame
    from vdiff.envs.maps import get_maze

    frame = MazeFrame.for_spec(get_maze("umaze"))
    obs = np.concatenate([frame.pos_to_sim(stream["observations"][:, :2]),
                          frame.vec_to_sim(stream["observations"][:, 2:])], axis=1)
    goal, act = frame.pos_to_sim(stream["goals"]), frame.vec_to_sim(stream["actions"])
    box = lambda n: spaces.Box(-np.inf, np.inf, (n,), np.float64)  # noqa: E731
    buffers, start = [], 0
    for k, stop in enumerate(episode_ends):
        last = stop + 1 if k < len(episode_ends) - 1 else stop
        t = last - start - 1
        buffers.append(EpisodeBuffer(
            id=k, observations={"observation": obs[start:last], "achieved_goal": obs[start:last, :2],
                                "desired_goal": goal[start:last]},
            actions=act[start:start + t], rewards=np.zeros(t), terminations=np.zeros(t, bool),
            truncations=np.arange(t) == t - 1, infos={}))
        start = stop
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MINARI_DATASETS_PATH", str(root))
        minari.create_dataset_from_buffers(
            "D4RL/pointmaze/umaze-v2", buffers, algorithm_name="test", data_format=fmt,
            observation_space=spaces.Dict({"observation": box(4), "achieved_goal": box(2),
                                           "desired_goal": box(2)}),
            action_space=spaces.Box(-1, 1, (2,), np.float64))


@pytest.mark.filterwarnings("ignore")  # Minari warns of the metadata a test dataset leaves out
@pytest.mark.parametrize("fmt", ["hdf5", "arrow"])
def test_minari_datasets_load_through_minari_in_every_storage_format(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fmt: str) -> None:
    rng = np.random.default_rng(1)
    n = 121
    stream = {"observations": np.concatenate([rng.uniform(0.5, 3.2, (n, 2)), rng.uniform(-5, 5, (n, 2))], axis=1),
              "actions": rng.uniform(-1, 1, (n, 2)), "goals": rng.uniform(0.5, 3.2, (n, 2))}
    ends = [40, 90, 121]
    _minari_written_by_minari(tmp_path / "minari", stream, ends, fmt)
    _minari_dataset(tmp_path / "by_hand", stream, ends)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    data = load_dataset("D4RL/pointmaze/umaze-v2")
    hand = load_dataset(tmp_path / "by_hand" / "D4RL" / "pointmaze" / "umaze-v2" / "data" / "main_data.hdf5")
    assert data["observations"].shape == (120, 4)
    for key in hand:  # Minari's reading and our h5py reading give the same stream
        np.testing.assert_array_equal(data[key], hand[key], err_msg=key)
    np.testing.assert_allclose(data["observations"], stream["observations"][:120], atol=1e-5)
    np.testing.assert_array_equal(np.flatnonzero(data["timeouts"]), [39, 89, 119])
    assert not data["resets"].any()


@pytest.mark.filterwarnings("ignore")
def test_an_arrow_minari_dataset_without_minari_asks_for_the_extra(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    stream = {"observations": np.ones((11, 4)), "actions": np.zeros((11, 2)), "goals": np.ones((11, 2))}
    _minari_written_by_minari(tmp_path, stream, [11], "arrow")
    monkeypatch.setitem(__import__("sys").modules, "minari", None)  # as if not installed
    with pytest.raises(DatasetError, match=r"needs the minari extra: pip install -e '.\[minari\]'"):
        load_dataset(tmp_path / "D4RL" / "pointmaze" / "umaze-v2")


@pytest.mark.filterwarnings("ignore")
def test_a_minari_dataset_minari_refuses_is_read_by_our_hdf5_reader(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    stream = {"observations": np.concatenate([rng.uniform(0.5, 3.2, (31, 2)), rng.uniform(-5, 5, (31, 2))], axis=1),
              "actions": rng.uniform(-1, 1, (31, 2)), "goals": rng.uniform(0.5, 3.2, (31, 2))}
    folder = _minari_dataset(tmp_path, stream, [31])
    expected = load_dataset(folder / "data" / "main_data.hdf5")
    (folder / "data" / "metadata.json").write_text('{"minari_version": "99.0"}')  # Minari: unsupported
    data = load_dataset(folder)
    for key in expected:
        np.testing.assert_array_equal(data[key], expected[key], err_msg=key)


def test_minari_integer_observations_are_rejected(tmp_path: Path) -> None:
    folder = tmp_path / "main_data.hdf5"
    with h5py.File(folder, "w") as f:
        g = f.create_group("episode_0")
        g.create_dataset("observations/observation", data=np.ones((4, 4), np.int32))
        g.create_dataset("observations/desired_goal", data=np.ones((4, 2)))
        g.create_dataset("actions", data=np.zeros((3, 2)))
    with pytest.raises(DatasetError, match="observation' holds int32 values, expected floating"):
        load_dataset(folder, maze="umaze")


def test_minari_without_maze_name_needs_maze(tmp_path: Path) -> None:
    with h5py.File(tmp_path / "main_data.hdf5", "w") as f:
        f.create_group("episode_0")
    with pytest.raises(DatasetError, match="pass maze="):
        load_dataset(tmp_path / "main_data.hdf5")


# ------------------------------------------------------------------------------ defaults


def test_default_dataset_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("VDIFF_DATA_DIR", raising=False)
    monkeypatch.chdir(tmp_path)
    assert default_dataset_path("umaze") == tmp_path / "data" / "maze2d-umaze-v1.hdf5"
    monkeypatch.setenv("VDIFF_DATA_DIR", str(tmp_path / "elsewhere"))
    assert default_dataset_path("maze2d-large-v1") == tmp_path / "elsewhere" / "maze2d-large-v1.hdf5"
    assert default_dataset_path("large", steps=4_000_000, seed=0).name == "maze2d-large-v1.hdf5"
    # Another size or seed never takes the place of the default file.
    assert default_dataset_path("umaze", steps=20_000).name == "maze2d-umaze-v1-20000steps-seed0.hdf5"
    assert default_dataset_path("umaze", seed=2).name == "maze2d-umaze-v1-1000000steps-seed2.hdf5"


def test_ensure_dataset_generates_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog) -> None:
    monkeypatch.setenv("VDIFF_DATA_DIR", str(tmp_path))
    calls = []

    def fake_generate(maze, steps=None, seed=0, out=None, progress=True):
        calls.append((maze, steps, seed))
        return write_dataset(out, io_layout(), {"maze": maze})

    def io_layout():
        from vdiff.data.generate import stream_to_layout

        n = 10
        return stream_to_layout({"observations": np.ones((n, 4)), "actions": np.zeros((n, 2)),
                                 "goals": np.ones((n, 2)), "timeouts": np.zeros(n, bool)}, (1.0, 1.0))

    monkeypatch.setattr("vdiff.data.generate.generate_dataset", fake_generate)
    caplog.set_level("INFO", logger="vdiff.data")
    first = ensure_dataset("umaze", steps=10, seed=3)
    second = ensure_dataset("umaze", steps=10, seed=3)
    assert first == second == tmp_path / "maze2d-umaze-v1-10steps-seed3.hdf5" and first.exists()
    assert calls == [("umaze", 10, 3)]
    assert "missing: generating" in caplog.text and "using dataset" in caplog.text
    assert io.infer_maze(first) == "umaze"

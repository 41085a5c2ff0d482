"""The learned dynamics: episodes never crossed, a known linear system learned to a stated
tolerance through `train_dynamics`, a pickle-free file that round-trips bit for bit, and a
config that refuses bad values in one line."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
import torch

from vdiff.cli import main
from vdiff.config import ConfigError
from vdiff.data.io import write_dataset
from vdiff.dynamics import load_dynamics, save_dynamics
from vdiff.dynamics.config import load_dynamics_config
from vdiff.dynamics.data import episode_transitions
from vdiff.dynamics.train import train_dynamics
from vdiff.models.dynamics import DynamicsEnsemble

EPISODE = 50
DT, DECAY, GAIN = 0.05, 0.9, 0.5  # x' = x + DT v', v' = DECAY v + GAIN u


def linear_stream(n: int = 6000, seed: int = 0) -> dict[str, np.ndarray]:
    """A known linear point mass; every EPISODE steps the state jumps to a fresh random one
    (a timeout), so a transition across an episode end is a large, unlearnable error."""
    rng = np.random.default_rng(seed)
    obs = np.empty((n, 4))
    act = rng.uniform(-1, 1, size=(n, 2))
    for t in range(n):
        if t % EPISODE == 0:
            obs[t] = np.concatenate([rng.uniform(0.5, 3.5, 2), rng.uniform(-2, 2, 2)])
        else:
            v = DECAY * obs[t - 1, 2:] + GAIN * act[t - 1]
            obs[t] = np.concatenate([obs[t - 1, :2] + DT * v, v])
    timeouts = np.zeros(n, dtype=bool)
    timeouts[EPISODE - 1::EPISODE] = True
    o = obs.astype(np.float32)
    return {"observations": o, "actions": act.astype(np.float32),
            "rewards": np.zeros(n, np.float32), "terminals": np.zeros(n, bool),
            "timeouts": timeouts, "infos/goal": np.zeros((n, 2), np.float32),
            "infos/qpos": np.ascontiguousarray(o[:, :2]), "infos/qvel": np.ascontiguousarray(o[:, 2:])}


def test_transitions_stay_inside_episodes():
    from vdiff.data.windows import episode_bounds, segment_ends

    data = linear_stream(n=500)
    bounds = episode_bounds(segment_ends(data, "timeouts"))
    tr = episode_transitions(data["observations"], data["actions"], bounds)
    assert len(bounds) == 10 and len(tr.states) == 500 - 10  # one lost per episode end
    # each kept pair is one step of the known dynamics: no pair spans a jump
    v = DECAY * tr.states[:, 2:] + GAIN * tr.actions
    np.testing.assert_allclose(tr.next_states[:, 2:], v, atol=1e-5)
    whole = episode_transitions(data["observations"], data["actions"], np.array([[0, 500]]))
    jumps = np.abs(whole.next_states[:, 2:] - DECAY * whole.states[:, 2:] - GAIN * whole.actions)
    assert (jumps.max(1) > 0.1).sum() == 9  # what the cut removes: the 9 jumps


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("dyn")
    path = write_dataset(root / "linear.hdf5", linear_stream(), {"maze": "umaze"})
    cfg = load_dynamics_config([
        "maze=umaze", "budget=smoke", f"run_dir={root / 'runs'}", f"data.path={path}",
        "model.members=2", "model.hidden=[64,64]", "model.support_cell=0",  # no walls here
        "train.max_steps=1500", "train.lr=3e-3",
        "train.val_every=500", "train.progress=false", "eval.rollout_steps=16",
        "eval.windows=50", "eval.probe_starts=10", "data.val_fraction=0.1"])
    return cfg, train_dynamics(cfg)


def test_ensemble_learns_a_known_linear_system(trained):
    cfg, metrics = trained
    one = metrics["learned"]["one_step"]
    # velocities span ~+-2.5 and positions move ~0.1 a step: errors 100x below that
    assert one["vel_rmse"] < 0.02 and one["pos_rmse"] < 1e-3, one
    assert metrics["learned"]["open_loop"]["final_pos_error_mean"] < 0.02
    model = load_dynamics(metrics["model"])
    assert model.meta["maze"] == "umaze" and model.meta["train_steps"] == 1500
    assert model.meta["dataset"]["segmentation"] == "timeouts"
    assert model.meta["config"]["model"]["hidden"] == [64, 64]
    # the fitted prior's tau: the position step per unit of the *current* velocity
    assert float(model.tau) == pytest.approx(DT * DECAY, rel=0.05)
    s = torch.tensor([[1.0, 2.0, 0.5, -1.0]])
    u = torch.tensor([[0.3, -0.7]])
    nxt, spread = model.step(s, u)
    v = DECAY * s[:, 2:] + GAIN * u
    torch.testing.assert_close(nxt, torch.cat([s[:, :2] + DT * v, v], 1), atol=0.02, rtol=0)
    assert spread.shape == (1,) and float(spread) >= 0
    saved = json.loads((Path(metrics["model"]).parent / "metrics.json").read_text())
    assert saved["learned"]["one_step"] == one


def test_the_support_map_stops_a_step_leaving_the_visited_positions_per_axis():
    model = DynamicsEnsemble(4, 2, members=2, hidden=(8,))
    xy = torch.cartesian_prod(torch.linspace(0, 1, 41), torch.linspace(0, 1, 41))  # [0, 1]^2
    model.fit_support(xy, cell=0.1)
    assert model.in_support(torch.tensor([[0.5, 0.5], [1.05, 0.5], [1.25, 0.5], [-0.5, 2.0]])).tolist() \
        == [True, True, False, False]  # the grid reaches one cell past the data's box
    state = torch.tensor([[0.9, 0.5, 3.0, 1.0], [0.5, 0.5, 1.0, 1.0]])
    nxt = torch.tensor([[1.3, 0.6, 3.0, 1.0], [0.6, 0.6, 1.0, 1.0]])
    kept = model.stay_in_support(state, nxt)
    # the first leaves along x only: x stays, vx is zeroed, y moves on; the second is inside
    torch.testing.assert_close(kept, torch.tensor([[0.9, 0.6, 0.0, 1.0], [0.6, 0.6, 1.0, 1.0]]))


def _staircase_map(cell: float = 0.05) -> DynamicsEnsemble:
    """Visited positions below a ragged edge: y <= 1 + 0.1 * (floor(x / 0.2) % 2), a
    corridor wall with a step every 0.2 (as the data's grid has along real walls)."""
    model = DynamicsEnsemble(4, 2, members=2, hidden=(8,))
    x, y = torch.meshgrid(torch.arange(0, 3, 0.01), torch.arange(0, 1.2, 0.01), indexing="ij")
    keep = y <= 1 + 0.1 * ((x / 0.2).floor() % 2)
    model.fit_support(torch.stack([x[keep], y[keep]], -1), cell=cell)
    return model


def _drive(model: DynamicsEnsemble, contact: str, steps: int = 200) -> torch.Tensor:
    """A particle pushed diagonally into the edge (+x along it, +y into it) for ``steps``."""
    state = torch.tensor([[0.5, 0.9, 0.0, 0.0]], dtype=torch.float64)
    model = model.double()
    for _ in range(steps):
        v = state[:, 2:] * 0.9 + torch.tensor([[0.5, 0.5]], dtype=torch.float64)
        nxt = torch.cat([state[:, :2] + 0.01 * v, v], -1)
        state = (model.stay_in_support(state, nxt) if contact == "axis"
                 else model.slide_in_support(state, nxt, sigma=2.0))
    return state[0]


def test_the_smooth_contact_slides_along_a_ragged_learned_wall_where_the_axis_one_catches():
    model = _staircase_map()
    axis, smooth = _drive(model, "axis"), _drive(model, "smooth")
    # 200 steps at ~5 units/s along x: free, the particle would travel ~9.5; caught on the
    # first step of the edge, the axis contact stops it within 0.2 of its start
    assert axis[0] < 0.9 and abs(axis[2]) < 1e-12
    assert smooth[0] > 2.5  # it slid past the steps (the map ends at x ~3)
    # ... and stayed inside the learned wall's blurred edge (within a cell of the ragged one)
    assert smooth[1] < 1.1 + 0.05


def test_a_lower_contact_level_moves_the_learned_wall_out_to_that_level_of_the_field():
    model = _staircase_map().double()
    field = model.support_field(2.0)
    ends = {}
    for level in (0.5, 0.1):
        state = torch.tensor([[1.5, 0.9, 0.0, 0.0]], dtype=torch.float64)
        for _ in range(100):  # pushed straight into the edge (+y)
            v = state[:, 2:] * 0.9 + torch.tensor([[0.0, 0.5]], dtype=torch.float64)
            state = model.slide_in_support(state, torch.cat([state[:, :2] + 0.01 * v, v], -1),
                                           sigma=2.0, level=level)
        ends[level] = state[0]
        assert model.field_at(field, state[:, :2])[0].item() >= level - 1e-6  # held at its level
    assert ends[0.1][1] > ends[0.5][1] + 0.05  # further out, toward the unvisited free space
    at, u = ends[0.5][None], torch.full((1, 2), 0.3, dtype=torch.float64)
    free = model.step(at, u, use_support=False)[0]
    torch.testing.assert_close(  # step passes the level on
        model.step(at, u, contact="smooth", contact_sigma=2.0, contact_level=0.1)[0],
        model.slide_in_support(at, free, sigma=2.0, level=0.1))


def test_filled_holes_free_a_small_enclosed_unvisited_region_and_leave_walls_and_the_outside():
    """A 3 x 3 square of visited positions with two unvisited regions inside it: a room's
    centre of 0.3 x 0.3 (area 0.09) and a free-standing wall of 0.6 x 0.6 (0.36). Filling holes
    under 0.1 frees the centre alone; the region outside the square (the border's) stays."""
    model = DynamicsEnsemble(4, 2, members=1, hidden=(4,))
    x, y = torch.meshgrid(torch.arange(0.01, 3, 0.02), torch.arange(0.01, 3, 0.02), indexing="ij")
    centre = (x > 0.45) & (x < 0.75) & (y > 0.45) & (y < 0.75)
    wall = (x > 1.6) & (x < 2.2) & (y > 1.6) & (y < 2.2)
    keep = ~(centre | wall)
    model.fit_support(torch.stack([x[keep], y[keep]], -1), cell=0.05)
    points = torch.tensor([[0.6, 0.6], [1.9, 1.9], [-0.02, 1.5], [1.0, 1.0]], dtype=torch.float64)

    def visited(grid):
        idx = ((points - model.support_lo) / model.support_cell).floor().long()
        return grid[idx[:, 0], idx[:, 1]].tolist()

    assert visited(model.support) == [False, False, False, True]
    assert visited(model.filled_support(0.1)) == [True, False, False, True]
    assert visited(model.filled_support(0.5)) == [True, True, False, True]
    grown = model.filled_support(0.1) & ~model.support
    cells = model.support_lo + 0.05 * (torch.stack(torch.nonzero(grown, as_tuple=True), -1) + 0.5)
    assert grown.sum() > 0 and ((cells > 0.4) & (cells < 0.8)).all()  # the centre's cells only
    assert torch.equal(model.filled_support(0.0), model.support)
    areas = sorted(a for a in model.enclosed_regions()[1].tolist() if a > 0)
    assert len(areas) == 2 and areas[0] < 0.1 < 0.3 < areas[1] < 0.5  # the centre, the wall
    # the smooth contact walls with the filled map: a push along y = 0.6 is held at the
    # unfilled centre's edge and goes straight through the filled one
    state = torch.tensor([[0.3, 0.6, 0.0, 0.0]], dtype=torch.float64)
    ends = {}
    for holes in (0.0, 0.1):
        s = state.clone()
        for _ in range(60):  # +x at 0.01 a step, through the centre at x = 0.45 .. 0.75
            nxt = torch.cat([s[:, :2] + torch.tensor([[0.01, 0.0]], dtype=torch.float64),
                             torch.tensor([[1.0, 0.0]], dtype=torch.float64)], -1)
            s = model.double().slide_in_support(s, nxt, sigma=1.5, holes=holes)
        ends[holes] = s[0]
    assert ends[0.0][0] < 0.75  # held at the hole
    torch.testing.assert_close(ends[0.1], torch.tensor([0.9, 0.6, 1.0, 0.0], dtype=torch.float64))


def test_the_smooth_contact_leaves_inside_moves_alone_and_takes_only_the_outward_velocity():
    model = _staircase_map().double()
    # the second ends one step (0.04) beyond the edge (at y = 1.1 for 1.0 <= x < 1.2)
    state = torch.tensor([[1.0, 0.5, 1.0, 1.0], [1.08, 1.1, 2.0, 4.0]], dtype=torch.float64)
    nxt = torch.tensor([[1.01, 0.51, 1.0, 1.0], [1.1, 1.14, 2.0, 4.0]], dtype=torch.float64)
    kept = model.slide_in_support(state, nxt, sigma=2.0)
    torch.testing.assert_close(kept[0], nxt[0])  # deep inside: untouched, bit for bit
    value, grad = model.field_at(model.support_field(2.0), kept[1:, :2])
    assert value.item() >= 0.5 - 1e-6  # pulled back onto the edge
    normal = grad[0] / grad[0].norm()
    assert (kept[1, 2:] @ normal).item() > -1e-9  # no velocity left into the wall
    assert kept[1, 2].item() > 1.0  # along the edge it keeps moving (vx was 2; axis: 2, vy 0)
    # a particle outside the data (no map there) moves freely
    far = torch.tensor([[5.0, 5.0, 1.0, 0.0]], dtype=torch.float64)
    torch.testing.assert_close(model.slide_in_support(far, far + 0.01, sigma=2.0), far + 0.01)
    with pytest.raises(ValueError, match="contact must be one of"):
        model.step(state.float(), torch.zeros(2, 2), contact="bounce")


def test_a_second_run_into_the_same_folder_is_refused(trained):
    cfg, _ = trained
    with pytest.raises(ValueError, match="exists"):
        train_dynamics(cfg)


def test_save_load_round_trips_bit_for_bit_without_pickle(tmp_path):
    torch.manual_seed(0)
    model = DynamicsEnsemble(4, 2, members=3, hidden=(16, 8))
    s, a = torch.randn(100, 4, dtype=torch.float64), torch.randn(100, 2, dtype=torch.float64)
    model.fit_normalization(s, a, s + 0.1 * torch.randn_like(s))
    model.fit_support(s[:, :2], cell=0.5)
    path = save_dynamics(tmp_path / "m.safetensors", model, {"maze": "umaze", "note": "x"})
    loaded = load_dynamics(path)
    original, back = model.state_dict(), loaded.state_dict()
    assert original.keys() == back.keys()
    for key in original:
        assert original[key].dtype == back[key].dtype and torch.equal(original[key], back[key]), key
    x, u = torch.randn(7, 4), torch.randn(7, 2)
    assert torch.equal(model.members_next(x, u), loaded.members_next(x, u))
    assert loaded.meta["note"] == "x" and loaded.meta["architecture"]["hidden"] == [16, 8]
    assert loaded.has_support and loaded.support.shape == model.support.shape
    # the file is a JSON header and raw tensor bytes, nothing else (safetensors' layout)
    raw = path.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    tensor_bytes = sum(v.numel() * v.element_size() for v in original.values())
    assert len(raw) == 8 + n + tensor_bytes
    assert set(header) - {"__metadata__"} == set(original)


def test_load_refuses_missing_and_foreign_files_in_one_line(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such dynamics model file"):
        load_dynamics(tmp_path / "none.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a readable safetensors file"):
        load_dynamics(junk)
    from safetensors.torch import save_file

    save_file({"w": torch.zeros(2)}, str(tmp_path / "other.safetensors"))
    with pytest.raises(ValueError, match="not a vdiff dynamics model"):
        load_dynamics(tmp_path / "other.safetensors")


@pytest.mark.parametrize("override, key", [
    ("model.members=0", "model.members"),
    ("model.hidden=[]", "model.hidden"),
    ("train.lr=-1", "train.lr"),
    ("data.segmentation=fixed_goal", "data.segmentation"),
    ("eval.rollout_steps=0", "eval.rollout_steps"),
    ("model.support_cell=-0.1", "model.support_cell"),
    ("maze=castle", "maze"),
    ("train.lr=fast", "train.lr"),
    ("model.width=3", "model.width"),
    ("budget=huge", "budget"),
])
def test_config_refuses_bad_values_in_one_line(override, key):
    with pytest.raises(ConfigError) as err:
        load_dynamics_config([override])
    assert str(err.value).startswith(key) and "\n" not in str(err.value)


def test_cli_reports_a_bad_config_in_one_line_with_exit_code_2(capsys):
    assert main(["dynamics", "train", "model.members=0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vdiff: error: model.members: must be >= 1") and "\n" not in err
    assert main(["dynamics", "train", "budget=smoke", "--show-config"]) == 0
    assert "run folder: runs/umaze/dynamics-smoke/seed0" in capsys.readouterr().out


def _u_map() -> DynamicsEnsemble:
    """Visited positions of a U: two arms x in [0, 1] and [2, 3], y in [0, 3], joined by
    y in [0, 1]; the wall between the arms is 1 wide (the gap x in (1, 2), y > 1)."""
    model = DynamicsEnsemble(4, 2, members=2, hidden=(8,))
    x, y = torch.meshgrid(torch.arange(0, 3, 0.01), torch.arange(0, 3, 0.01), indexing="ij")
    keep = (y <= 1) | (x <= 1) | (x >= 2)
    model.fit_support(torch.stack([x[keep], y[keep]], -1), cell=0.05)
    return model.double()


def test_geodesic_distances_go_round_the_learned_wall_not_through_it():
    model = _u_map()
    goal = torch.tensor([0.5, 2.5], dtype=torch.float64)  # top of the left arm
    field = model.geodesic_field(goal, sigma=1.5, level=0.5)
    pts = torch.tensor([[0.5, 2.5], [0.5, 1.5], [2.5, 2.5], [2.5, 0.5]], dtype=torch.float64)
    dist = model.geodesic_at(field, pts)
    assert dist[0].item() == 0.0
    assert abs(dist[1].item() - 1.0) < 0.05  # straight down the arm, cell by cell
    # across the wall the straight line is 2.0; the path runs down, across and up: ~5 (its
    # corners cut by diagonal moves), and it is longer from the top than the bottom of that arm
    assert 4.0 < dist[2].item() < 5.2 and dist[2].item() > dist[3].item() > 2.0
    assert model.geodesic_field(goal, 1.5, 0.5) is field  # computed once per goal cell
    # a hair outside the learned wall (field 0.45 < level 0.5, as a rollout pressed on it
    # ends): the distance through the map's nearest cell, 0.56 straight to the goal, not
    # "no path" (the farthest distance plus the straight line, > 5)
    edge = torch.tensor([[1.06, 2.5]], dtype=torch.float64)
    assert float(model.field_at(model.support_field(1.5), edge)[0]) < 0.5
    assert 0.55 <= model.geodesic_at(field, edge).item() < 0.65
    assert float(model.geodesic_waypoint(field, edge, 0.2)[0, 0]) < 1.0  # back into the arm
    # the dataset's RMS step: tau times the velocities' RMS
    model.tau.fill_(0.01)
    model.in_mean[2:4] = torch.tensor([0.0, 3.0], dtype=torch.float64)
    model.in_std[2:4] = torch.tensor([4.0, 0.0], dtype=torch.float64)
    assert abs(model.speed - 0.05) < 1e-12

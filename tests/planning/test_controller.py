"""track(): Diffuser's waypoint controller toward plan row t + 1, clipped, settled past the end."""

import numpy as np
import pytest
import torch

from vdiff.planning.controller import track


def hand_plan():
    # one episode, H = 3 rows [x, y, vx, vy]
    return np.array([[[1.0, 1.0, 0.0, 0.0], [1.2, 1.1, 0.5, 0.25], [1.5, 1.4, 0.1, -0.2]]])


def test_formula_toward_next_row():
    plan = hand_plan()
    obs = np.array([[1.0, 1.05, 0.1, 0.05]])
    # t = 0 -> row 1: (1.2 - 1.0) + (0.5 - 0.1) = 0.6; (1.1 - 1.05) + (0.25 - 0.05) = 0.25
    np.testing.assert_allclose(track(plan, np.array([0]), obs), [[0.6, 0.25]], atol=1e-12)
    # t = 1 -> row 2 (last row, its own velocity): 0.5 + 0.0 = 0.5; 0.35 - 0.25 = 0.1
    np.testing.assert_allclose(track(plan, np.array([1]), obs), [[0.5, 0.1]], atol=1e-12)


def test_past_the_end_last_waypoint_zero_velocity():
    plan = hand_plan()
    obs = np.array([[1.3, 1.5, 0.2, -0.1]])
    # t = 2, 3, 50: row 2 position, zero velocity: (1.5 - 1.3) - 0.2 = 0.0; (1.4 - 1.5) + 0.1 = 0.0
    for t in (2, 3, 50):
        np.testing.assert_allclose(track(plan, np.array([t]), obs), [[0.0, 0.0]], atol=1e-12)
    obs2 = np.array([[1.0, 1.0, 0.0, 0.0]])
    np.testing.assert_allclose(track(plan, np.array([7]), obs2), [[0.5, 0.4]], atol=1e-12)


def test_clipping_and_batch_with_own_step_indices():
    plan = np.concatenate([hand_plan(), hand_plan() + np.array([3.0, -2.0, 0.0, 0.0])])
    obs = np.array([[1.0, 1.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0]])
    out = track(plan, np.array([0, 5]), obs)
    # episode 0 at t=0: row 1 -> 0.2 + 0.5 = 0.7, 0.1 + 0.25 = 0.35
    # episode 1 past the end: (4.5 - 1) = 3.5 -> 1, (-0.6 - 1) = -1.6 -> -1
    np.testing.assert_allclose(out, [[0.7, 0.35], [1.0, -1.0]], atol=1e-12)
    unclipped = track(plan, np.array([0, 5]), obs, clip=None)
    np.testing.assert_allclose(unclipped[1], [3.5, -1.6], atol=1e-12)
    assert isinstance(out, np.ndarray) and out.shape == (2, 2)


def test_torch_inputs_give_torch_and_same_values():
    plan = hand_plan()
    obs = np.array([[1.0, 1.05, 0.1, 0.05]])
    out = track(torch.from_numpy(plan).float(), torch.tensor([0]), torch.from_numpy(obs))
    assert isinstance(out, torch.Tensor)
    np.testing.assert_allclose(out.numpy(), [[0.6, 0.25]], atol=1e-6)


def test_shape_errors():
    plan = hand_plan()
    with pytest.raises(ValueError, match="obs"):
        track(plan, np.array([0]), np.zeros((2, 4)))
    with pytest.raises(ValueError, match="t_in_plan"):
        track(plan, np.array([0, 1]), np.zeros((1, 4)))
    with pytest.raises(ValueError, match=">= 0"):
        track(plan, np.array([-1]), np.zeros((1, 4)))

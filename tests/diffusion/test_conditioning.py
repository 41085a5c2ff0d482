"""Conditioning is a mask and values; only the state part of a conditioned row is set."""

import pytest
import torch

from vdiff.diffusion import Conditioning

B, H, A, OBS = 3, 8, 2, 4


def test_start_goal_sets_state_part_of_first_and_last_row():
    start, goal = torch.randn(B, OBS), torch.randn(B, OBS)
    c = Conditioning.start_goal(start, goal, H, A)
    assert c.mask.shape == (B, H, A + OBS) and c.mask.dtype == torch.bool
    expected = torch.zeros(B, H, A + OBS, dtype=torch.bool)
    expected[:, [0, H - 1], A:] = True
    assert torch.equal(c.mask, expected)
    x = c.apply(torch.full((B, H, A + OBS), 7.0))
    assert torch.equal(x[:, 0, A:], start) and torch.equal(x[:, -1, A:], goal)
    assert (x[:, :, :A] == 7.0).all() and (x[:, 1:-1] == 7.0).all()  # actions and others free


def test_from_states_any_rows_and_negative_rows():
    s = {0: torch.zeros(B, OBS), 3: torch.ones(B, OBS), -1: 2 * torch.ones(B, OBS)}
    c = Conditioning.from_states(s, H, A)
    assert c.mask[:, [0, 3, H - 1], A:].all() and c.mask.sum() == 3 * B * OBS
    assert (c.values[:, H - 1, A:] == 2).all()


def test_from_trajectory_takes_its_own_first_and_last_state():
    x = torch.randn(B, H, A + OBS)
    c = Conditioning.from_trajectory(x, A)
    y = c.apply(torch.zeros_like(x))
    assert torch.equal(y[:, 0, A:], x[:, 0, A:]) and torch.equal(y[:, -1, A:], x[:, -1, A:])


def test_apply_keeps_dtype_and_repeat_interleave():
    c = Conditioning.start_goal(torch.randn(B, OBS, dtype=torch.float64), torch.randn(B, OBS), H, A)
    assert c.apply(torch.zeros(B, H, A + OBS)).dtype == torch.float32
    r = c.repeat_interleave(2)
    assert r.mask.shape[0] == 2 * B and torch.equal(r.values[2], c.values[1])


def test_bad_conditions_are_clear_errors():
    with pytest.raises(ValueError, match="outside a horizon"):
        Conditioning.from_states({H: torch.zeros(B, OBS)}, H, A)
    with pytest.raises(ValueError, match=r"must be \[B=3, obs_dim=4\]"):
        Conditioning.from_states({0: torch.zeros(B, OBS), 1: torch.zeros(B, 3)}, H, A)
    with pytest.raises(ValueError, match="must be bool"):
        Conditioning(torch.zeros(B, H, 6), torch.zeros(B, H, 6))

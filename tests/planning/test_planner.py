"""Planner: one batched sampling call, start and goal honoured exactly after unnormalization."""

import numpy as np
import pytest
import torch

from vdiff.data.normalizers import LimitsNormalizer
from vdiff.diffusion import GaussianDiffusion
from vdiff.models import TemporalUnet
from vdiff.planning import Planner

A, S = 2, 4  # action_dim, obs_dim
D = A + S


def fitted_normalizer(dim=D, seed=0):
    rng = np.random.default_rng(seed)
    lo = np.array([-1.0, -1.0, 0.43, 0.57, -5.2, -5.0])[-dim:]
    hi = np.array([1.0, 1.0, 3.22, 3.22, 5.1, 5.3])[-dim:]
    data = rng.uniform(lo, hi, size=(500, dim))
    return LimitsNormalizer(dim).fit(np.concatenate([data, lo[None], hi[None]]))


class CountingDenoiser:
    """An analytic x0 denoiser (a fixed smooth map of x_t) that records every call."""

    def __init__(self):
        self.batches = []

    def __call__(self, x, t):
        self.batches.append(x.shape[0])
        return torch.tanh(0.8 * x + 0.01 * t.float()[:, None, None])


def make_planner(horizon=16, steps=None, sampler="ddpm", normalizer=None, param="x0", T=10):
    diffusion = GaussianDiffusion(T, param, eta=0.0)
    model = CountingDenoiser()
    planner = Planner(
        diffusion,
        model,
        normalizer or fitted_normalizer(),
        horizon,
        A,
        S,
        sampling_steps=steps,
        sampler=sampler,
    )
    return planner, model


START = np.array([[3.0, 1.0, 0.3, -0.2], [1.0, 1.0, 0.0, 0.0], [3.1, 3.0, -1.5, 2.0]])
GOAL = np.array([[1.0, 1.0], [3.0, 3.0], [1.0, 2.0]])


def test_start_and_goal_exact_and_shapes():
    planner, model = make_planner(horizon=16)
    plans = planner.plan(START, GOAL, k=2, generator=torch.Generator().manual_seed(0))
    assert isinstance(plans, np.ndarray) and plans.dtype == np.float64
    assert plans.shape == (3, 2, 16, D)
    goal_state = np.concatenate([GOAL, np.zeros((3, 2))], axis=1)
    np.testing.assert_allclose(plans[:, :, 0, A:], np.repeat(START[:, None], 2, 1), atol=1e-5)
    np.testing.assert_allclose(plans[:, :, -1, A:], np.repeat(goal_state[:, None], 2, 1), atol=1e-5)
    # one batched call per reverse step, all N * k trajectories together
    assert model.batches == [6] * 10
    # the k candidates of an episode are different samples
    assert np.abs(plans[:, 0, 1:-1] - plans[:, 1, 1:-1]).max() > 1e-3
    assert np.isfinite(plans).all()


def test_generator_reproducible_and_fewer_steps():
    planner, model = make_planner(steps=4, sampler="ddim")
    a = planner.plan(START, GOAL, generator=torch.Generator().manual_seed(3))
    b = planner.plan(START, GOAL, generator=torch.Generator().manual_seed(3))
    np.testing.assert_array_equal(a, b)
    assert model.batches == [3] * 4 + [3] * 4


def test_only_state_statistics_apply_to_states():
    # action dims with a wild range must not leak into the state conditioning
    norm = fitted_normalizer()
    norm.center[:A] = 40.0
    norm.scale[:A] = 100.0
    planner, _ = make_planner(normalizer=norm)
    plans = planner.plan(START, GOAL)
    np.testing.assert_allclose(plans[:, 0, 0, A:], START, atol=1e-5)
    # and a state-only normalizer works the same way
    planner4, _ = make_planner(normalizer=fitted_normalizer(dim=S))
    plans4 = planner4.plan(START, GOAL)
    np.testing.assert_allclose(plans4[:, 0, 0, A:], START, atol=1e-5)
    np.testing.assert_allclose(plans4[:, 0, -1, A : A + 2], GOAL, atol=1e-5)


def test_plan_conditioned_any_row_and_warm_start():
    planner, model = make_planner(horizon=16)
    mid = np.array([[2.0, 3.0, 0.5, 0.5]] * 3)
    goal_state = planner.goal_state(GOAL)
    plans = planner.plan_conditioned({0: START, 5: mid, -1: goal_state}, k=1)
    np.testing.assert_allclose(plans[:, 0, 5, A:], mid, atol=1e-5)
    np.testing.assert_allclose(plans[:, 0, 15, A:], goal_state, atol=1e-5)
    model.batches.clear()
    warm = planner.plan_conditioned({5: mid}, x_init=plans, t_start=3)
    assert warm.shape == (3, 1, 16, D) and model.batches == [3] * 4
    np.testing.assert_allclose(warm[:, 0, 5, A:], mid, atol=1e-5)


def test_real_unet_end_to_end_and_errors():
    torch.manual_seed(0)
    model = TemporalUnet(D, dim=8)
    diffusion = GaussianDiffusion(5, "v", eta=0.5)
    planner = Planner(diffusion, model, fitted_normalizer(), 12, A, S)
    plans = planner.plan(START[:2], GOAL[:2], k=3)
    assert plans.shape == (2, 3, 12, D)
    np.testing.assert_allclose(plans[:, :, 0, A:], np.repeat(START[:2, None], 3, 1), atol=1e-5)
    with pytest.raises(ValueError, match="H=10"):
        Planner(diffusion, model, fitted_normalizer(), 10, A, S)
    with pytest.raises(ValueError, match="normalizer dim"):
        Planner(diffusion, model, LimitsNormalizer(5), 12, A, S)
    with pytest.raises(ValueError, match="goal_xy"):
        planner.plan(START, np.zeros((3, 3)))


def test_goal_rows_move_each_candidates_goal_and_hold_it():
    """Candidate j arrives on goal_rows[j] (the goal state there, exactly) and stays: every
    later row is the goal at rest with zero action; a candidate left on row H - 1 is the
    plain plan of the same noise."""
    planner, _ = make_planner(horizon=16)
    H = planner.horizon
    goal_state = planner.goal_state(GOAL)
    states = {0: START, H - 1: goal_state}
    plain = planner.plan_conditioned(states, k=3, generator=torch.Generator().manual_seed(0))
    plans = planner.plan_conditioned(states, k=3, generator=torch.Generator().manual_seed(0),
                                     goal_rows=[H - 1, 7, 3])
    np.testing.assert_allclose(plans[:, 0], plain[:, 0], atol=1e-12)
    for j, g in ((1, 7), (2, 3)):
        np.testing.assert_allclose(plans[:, j, 0, A:], START, atol=1e-5)
        np.testing.assert_allclose(plans[:, j, g:, A:], np.repeat(goal_state[:, None], H - g, 1),
                                   atol=1e-5)
        assert np.all(plans[:, j, g + 1:, :A] == 0.0)
        # before arriving the plan is free: not already at the goal one row early
        assert np.abs(plans[:, j, g - 1, A:A + 2] - GOAL).max() > 1e-3
    with pytest.raises(ValueError, match="one row per candidate"):
        planner.plan_conditioned(states, k=3, goal_rows=[3, 4])
    with pytest.raises(ValueError, match=r"goal_rows must lie in \[1, 15\]"):
        planner.plan_conditioned(states, k=2, goal_rows=[0, 15])
    with pytest.raises(ValueError, match=r"goal_rows must lie in \[6, 15\]"):
        planner.plan_conditioned({0: START, 5: START, H - 1: goal_state}, k=1, goal_rows=[5])


def test_warm_start_denoises_from_x_init_re_noised_to_t_start():
    """An x0 model that returns x_t: from t_start = 0 one step gives clip(x_t) with x_t =
    sqrt(abar_0) x_init + sqrt(1 - abar_0) z, so the plan is x_init up to a little noise
    (exactly that formula); from t_start = T - 1 it starts from (almost) pure noise and
    ends far from x_init. A sampler that ignored x_init would be far in both cases."""
    T, H = 100, 16
    diffusion = GaussianDiffusion(T, "x0")
    planner = Planner(diffusion, lambda x, t: x, fitted_normalizer(), H, A, S)
    rng = np.random.default_rng(0)
    lo, hi = np.array([-1, -1, 0.5, 0.6, -4, -4.0]), np.array([1, 1, 3.1, 3.1, 4, 4.0])
    x_init = rng.uniform(lo, hi, size=(3, 1, H, D))  # raw plans inside the limits
    states = {0: x_init[:, 0, 0, A:]}
    free = np.ones((H, D), dtype=bool)
    free[0, A:] = False  # the conditioned entries are exact either way
    normed = planner.normalize_plans(x_init).numpy()  # [3, 1, H, D] in [-1, 1]

    def gap(t_start, seed=0):
        warm = planner.plan_conditioned(states, x_init=x_init, t_start=t_start,
                                        generator=torch.Generator().manual_seed(seed))
        np.testing.assert_allclose(warm[:, 0, 0, A:], states[0], atol=1e-5)
        return warm, np.abs(planner.normalize_plans(warm).numpy() - normed)[:, 0][:, free]

    warm, near = gap(0)
    z = torch.randn((3, H, D), generator=torch.Generator().manual_seed(0)).numpy()
    abar0 = float(diffusion.alphas_cumprod[0])
    assert 1 - abar0 < 1e-3  # T = 100: step 0 adds noise of std ~0.025
    expected = np.clip(np.sqrt(abar0) * normed[:, 0] + np.sqrt(1 - abar0) * z, -1, 1)
    got = planner.normalize_plans(warm).numpy()[:, 0]
    np.testing.assert_allclose(got[:, free], expected[:, free], atol=1e-5)
    assert near.mean() < 0.03 and near.max() < 0.15
    _, far = gap(T - 1)
    assert far.mean() > 0.3 and far.mean() > 10 * near.mean()
    # in between, the further back it re-noises, the further from x_init
    means = [gap(t)[1].mean() for t in (0, 10, 50, T - 1)]
    assert means == sorted(means)

"""sweeps/horizon.py on the smoke budget: trials complete, the SQLite study resumes, a
sampling-only change reuses the trained model, pruning stops a run, the report is written."""

from __future__ import annotations

import copy
import importlib.util
import sys
from pathlib import Path

import optuna
import pytest
import torch
from optuna.trial import TrialState

from vdiff.config import load_config
from vdiff.training import sweep
from vdiff.training import train as train_mod
from vdiff.training.loading import load_system, with_eta

ROOT = Path(__file__).resolve().parents[2]


def _load_script():
    spec = importlib.util.spec_from_file_location("sweeps_horizon", ROOT / "sweeps" / "horizon.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


horizon = _load_script()

# A tiny dataset and training (30 steps, one validation) and 2 evaluation episodes a trial.
SMOKE = ["data.generate_steps=5000", "train.max_steps=30", "train.val_every=30",
         "train.ckpt_every=10", "eval.episodes=2", "eval.figure=false", "train.num_threads=1"]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    path = tmp_path_factory.mktemp("sweep")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VDIFF_DATA_DIR", str(path / "data"))
        yield path


@pytest.fixture
def count_trainings(monkeypatch):
    calls = []
    real = train_mod.train

    def counting(cfg, extra_callbacks=()):
        calls.append(cfg)
        return real(cfg, extra_callbacks)

    monkeypatch.setattr(train_mod, "train", counting)
    return calls


def _argv(workdir: Path, study: str, trials: int, *extra: str) -> list[str]:
    return ["--budget", "smoke", "--study", study, "--trials", str(trials), "--T", "4",
            "--H", "16", "--params", "v", "--episodes", "2", "--latency-reps", "1", "--seed", "0",
            "--results-dir", str(workdir / "results"), "--models-dir", str(workdir / "models"),
            *extra, *SMOKE]


def _trials(workdir: Path, study: str):
    storage = f"sqlite:///{workdir / 'results' / study}.db"
    return optuna.load_study(study_name=study, storage=storage).get_trials()


def test_sweep_resumes_reuses_the_model_and_writes_the_report(workdir, count_trainings):
    # Only eta varies (T, H and the parameterization have one choice): one training in all.
    assert horizon.main(_argv(workdir, "smoke", 2)) == 0
    trials = _trials(workdir, "smoke")
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 2
    assert [t.user_attrs["trained"] for t in trials] == [True, False]
    assert trials[0].user_attrs["model"] == trials[1].user_attrs["model"]
    assert trials[0].params["eta"] != trials[1].params["eta"]
    assert all(t.user_attrs["decision_seconds"] > 0 for t in trials)
    assert len(count_trainings) == 1

    # The same command with a larger total continues the stored study.
    assert horizon.main(_argv(workdir, "smoke", 3)) == 0
    trials = _trials(workdir, "smoke")
    assert len(trials) == 3 and trials[2].state == TrialState.COMPLETE
    assert trials[2].user_attrs["trained"] is False
    assert len(count_trainings) == 1
    assert len([p for p in (workdir / "models").iterdir() if p.is_dir()]) == 1

    md = (workdir / "results" / "smoke.md").read_text()
    assert "## Best trials" in md and "95% of its own full-budget score" in md
    assert "| v | 4 | 16 |" in md.split("## Every (param, T, H) completed")[1]  # the one cell
    assert "optuna-dashboard sqlite:///" in md
    for axis in ("T", "H"):
        assert (workdir / "results" / f"smoke_score_vs_{axis}.png").stat().st_size > 0

    # A study made with other settings is not silently mixed in.
    with pytest.raises(SystemExit, match="other settings"):
        horizon.main(_argv(workdir, "smoke", 4, "--eta", "0:0.5"))


@pytest.fixture
def torch_threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def test_multi_objective_front_on_the_cached_model(workdir, count_trainings, torch_threads):
    torch.set_num_threads(2)  # a reused model skips train(): the trial still uses 1 thread
    assert horizon.main(_argv(workdir, "pareto", 2, "--multi-objective", "--cost", "rows")) == 0
    trials = _trials(workdir, "pareto")
    assert [t.user_attrs["torch_threads"] for t in trials] == [1, 1]
    assert all(len(t.values) == 2 for t in trials)
    assert trials[0].values[1] == 4 * 1 * 16  # sampling steps x candidates x H
    assert "## Pareto front" in (workdir / "results" / "pareto.md").read_text()
    assert len(count_trainings) == 0  # the model of the first test is reused


class _PruneAtOnce:
    def __init__(self):
        self.reports = []

    def report(self, value, step):
        self.reports.append((step, value))

    def should_prune(self):
        return True


def test_pruning_stops_training_and_the_next_trial_resumes_it(workdir):
    cfg = load_config(["budget=smoke", "maze.horizon=8", "diffusion.n_timesteps=2",
                       "train.progress=false", *SMOKE])
    cache = sweep.ModelCache(workdir / "prune-models")
    trial = _PruneAtOnce()
    with pytest.raises(optuna.TrialPruned):
        cache.get(cfg, [sweep.OptunaPruning(trial)])
    assert [step for step, _ in trial.reports] == [30]
    assert cache.lookup(cfg) is None  # unfinished: not reused as a trained model
    # The next trial samples with another eta (the same model): it resumes the pruned run
    # from its last checkpoint instead of training again in a folder of its own eta.
    model = cache.get(_changed(cfg, diffusion__eta=0.5))
    assert model.trained and model.record["metrics"]["global_step"] == 30
    assert cache.lookup(cfg).checkpoint == model.checkpoint
    runs = sorted(cache.folder(cfg).glob("*/*/seed*"))
    assert [r.parent.name for r in runs] == ["vd-v-T2-eta0-smoke"], runs

    # Sampling with another eta: new posterior variances, the same network.
    system = load_system(model.checkpoint)
    weights = {k: v.clone() for k, v in system.model.state_dict().items()}
    variance = system.diffusion.posterior_variance.clone()
    assert with_eta(system, 1.0) is system
    assert system.diffusion.eta == 1.0 and system.cfg.diffusion.eta == 1.0
    assert not torch.equal(system.diffusion.posterior_variance, variance)
    assert all(torch.equal(v, weights[k]) for k, v in system.model.state_dict().items())


def _changed(cfg, **values):
    """A copy of ``cfg`` with dotted keys set (quicker than composing a config each time)."""
    cfg = copy.deepcopy(cfg)
    for dotted, value in values.items():
        *parents, leaf = dotted.split("__")
        node = cfg
        for name in parents:
            node = getattr(node, name)
        setattr(node, leaf, value)
    return cfg


def test_training_hash_ignores_what_only_sampling_reads():
    cfg = load_config(["budget=smoke", "param=v"])
    h = sweep.training_hash(cfg)
    for sampling_only in ({"diffusion__eta": 0.7}, {"eval__sampling_steps": 4},
                          {"eval__episodes": 3}, {"eval__planner__k": 8}, {"maze__task": "multi"},
                          {"train__progress": False}, {"variant__name": "diffuser"}):
        assert sweep.training_hash(_changed(cfg, **sampling_only)) == h, sampling_only
    for training in ({"diffusion__n_timesteps": 4}, {"maze__horizon": 16},
                     {"diffusion__parameterization": "eps"}, {"seed": 1}, {"train__lr": 1e-4}):
        assert sweep.training_hash(_changed(cfg, **training)) != h, training
    # With the paper's VLB term the loss weights depend on eta through sigma_t.
    vlb = _changed(cfg, diffusion__vlb_term=True)
    assert sweep.training_hash(vlb) != sweep.training_hash(_changed(vlb, diffusion__eta=0.5))


def test_smallest_reaching_says_not_determined_without_the_points():
    space = {"parameterization": ["eps", "v"], "T": [8, 16, 32], "H": [32, 64, 128]}

    def row(p, t, h, score):
        return {"parameterization": p, "T": t, "H": h, "score": score}

    rows = [row("v", 32, 128, 1.0), row("v", 16, 128, 0.96), row("v", 8, 128, 0.5),
            row("v", 32, 64, 0.97), row("v", 16, 64, 0.99), row("eps", 16, 128, 1.2)]
    answer = horizon.smallest_reaching(rows, space)
    v = answer["v"]["own"]
    assert v["T"] == 16 and v["H"] == 64 and v["cheapest"] == (16, 64)
    assert v["T_untried_below"] == [] and v["H_untried_below"] == [32]
    assert answer["eps"]["full"] is None and answer["eps"]["own"] is None
    lines = "\n".join(horizon._answer_lines(answer, space))
    assert "not determined: no completed trial at T = 32, H = 128" in lines


def test_cross_design_enqueues_the_two_lines_once_for_every_worker():
    space = {"parameterization": ["eps", "v"], "T": [16, 32, 64], "H": [64, 128],
             "eta": [0.0, 1.0], "eta_grid": [0.0], "sampling_fraction": [1.0]}
    cells = horizon.cross_cells(space)
    # every T at H = 128 and H = 64 at T = 64, for each parameterization: 4 of the grid's 6
    assert sorted((c["parameterization"], c["T"], c["H"]) for c in cells) == sorted(
        (p, t, h) for p in ("eps", "v") for t, h in ((16, 128), (32, 128), (64, 128), (64, 64)))
    assert all(c["eta"] == 0.0 for c in cells)

    study = optuna.create_study(direction="maximize")
    assert horizon.enqueue_cross(study, space) == 8
    assert horizon.enqueue_cross(study, space) == 8  # a second worker adds nothing
    trial = study.ask()  # a worker takes one cell; the others still wait
    taken = {k: trial.suggest_categorical(k, space[k]) for k in ("parameterization", "T", "H")}
    study.tell(trial, 1.0)
    assert horizon.enqueue_cross(study, space) == 7
    assert sum(horizon._same_cell(c, taken) for c in cells) == 1  # it was one of them
    # a failed cell is enqueued again
    failed = study.ask()
    study.tell(failed, state=TrialState.FAIL)
    assert horizon.enqueue_cross(study, space) == 7
    # the full-budget cell comes first, every parameterization before the next cell
    assert [(c["parameterization"], c["T"], c["H"]) for c in cells[:3]] == [
        ("eps", 64, 128), ("v", 64, 128), ("eps", 32, 128)]


def test_a_cell_enqueued_twice_runs_once():
    # Two workers that start together may both enqueue a cell: the later trial is dropped.
    space = {"parameterization": ["v"], "T": [4], "H": [16], "eta": [0.0, 1.0],
             "eta_grid": [0.0], "sampling_fraction": [1.0]}
    cells = horizon.cross_cells(space)
    study = optuna.create_study(direction="maximize")
    for _ in range(2):
        study.enqueue_trial(cells[0], skip_if_exists=False)
    first, second = study.ask(), study.ask()
    values = {**cells[0], "sampling_fraction": 1.0}
    horizon.check_cross_cell(study, first.number, values, cells)
    with pytest.raises(horizon.NoCellLeft, match=f"trial {first.number} has this cell"):
        horizon.check_cross_cell(study, second.number, values, cells)
    with pytest.raises(horizon.NoCellLeft, match="taken"):  # a sampled, not a cross, cell
        horizon.check_cross_cell(study, 99, {**values, "T": 8}, cells)


def test_a_cross_worker_stops_when_no_cell_waits():
    study = optuna.create_study(direction="maximize")
    study.enqueue_trial({"T": 4})

    def objective(trial):
        return float(trial.suggest_categorical("T", [4, 8]))

    # n_trials=5, but only one cell waits: the worker runs it and stops
    study.optimize(objective, n_trials=5, callbacks=[horizon.stop_when_no_cell_waits])
    assert [t.params for t in study.trials] == [{"T": 4}]

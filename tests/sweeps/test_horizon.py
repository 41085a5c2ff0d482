"""sweeps/horizon.py on the smoke budget: trials complete, the SQLite study resumes, a
sampling-only change reuses the trained model, pruning stops a run, the report is written."""

from __future__ import annotations

import copy
from pathlib import Path

import optuna
import pytest
import torch
from optuna.trial import TrialState

from vdiff.config import load_config
from vdiff.planning.bundle import load_planner
from vdiff.training import sweep
from vdiff.training import train as train_mod

ROOT = Path(__file__).resolve().parents[2]


from vdiff.sweeps import design, horizon, storage  # noqa: E402
from vdiff.sweeps import report as reporting  # noqa: E402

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
    assert "![Pareto front](pareto_pareto_front.png)" in (workdir / "results" / "pareto.md").read_text()
    assert (workdir / "results" / "pareto_pareto_front.png").stat().st_size > 0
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
    assert [r.parent.name for r in runs] == [Path(cfg.run_name).parent.name], runs

    # Sampling with another eta: new posterior variances, the same network.
    planner = load_planner(model.checkpoint)
    weights = {k: v.clone() for k, v in planner.model.state_dict().items()}
    variance = planner.diffusion.posterior_variance.clone()
    other = planner.with_eta(1.0)
    assert other.diffusion.eta == 1.0 and other.cfg.diffusion.eta == 1.0
    assert other.config["diffusion"]["eta"] == 1.0
    assert planner.cfg.diffusion.eta != 1.0 and torch.equal(planner.diffusion.posterior_variance,
                                                            variance)  # the original unchanged
    assert not torch.equal(other.diffusion.posterior_variance, variance)
    assert other.model is planner.model  # the same network
    assert all(torch.equal(v, weights[k]) for k, v in other.model.state_dict().items())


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
    answer = reporting.smallest_reaching(rows, space)
    v = answer["v"]["own"]
    assert v["T"] == 16 and v["H"] == 64 and v["cheapest"] == (16, 64)
    assert v["T_untried_below"] == [] and v["H_untried_below"] == [32]
    assert answer["eps"]["full"] is None and answer["eps"]["own"] is None
    lines = "\n".join(reporting._answer_lines(answer, space))
    assert "not determined: no completed trial at T = 32, H = 128" in lines


def test_cross_design_enqueues_the_two_lines_once_for_every_worker():
    space = {"parameterization": ["eps", "v"], "T": [16, 32, 64], "H": [64, 128],
             "eta": [0.0, 1.0], "eta_grid": [0.0], "sampling_fraction": [1.0]}
    cells = design.cross_cells(space)
    # every T at H = 128 and H = 64 at T = 64, for each parameterization: 4 of the grid's 6
    assert sorted((c["parameterization"], c["T"], c["H"]) for c in cells) == sorted(
        (p, t, h) for p in ("eps", "v") for t, h in ((16, 128), (32, 128), (64, 128), (64, 64)))
    assert all(c["eta"] == 0.0 for c in cells)

    study = optuna.create_study(direction="maximize")
    assert design.enqueue_cross(study, space) == 8
    assert design.enqueue_cross(study, space) == 8  # a second worker adds nothing
    trial = study.ask()  # a worker takes one cell; the others still wait
    taken = {k: trial.suggest_categorical(k, space[k]) for k in ("parameterization", "T", "H")}
    study.tell(trial, 1.0)
    assert design.enqueue_cross(study, space) == 7
    assert sum(design._same_cell(c, taken) for c in cells) == 1  # it was one of them
    # a failed cell is enqueued again
    failed = study.ask()
    study.tell(failed, state=TrialState.FAIL)
    assert design.enqueue_cross(study, space) == 7
    # the full-budget cell comes first, every parameterization before the next cell
    assert [(c["parameterization"], c["T"], c["H"]) for c in cells[:3]] == [
        ("eps", 64, 128), ("v", 64, 128), ("eps", 32, 128)]


def test_a_cell_enqueued_twice_runs_once():
    # Two workers that start together may both enqueue a cell: the later trial is dropped.
    space = {"parameterization": ["v"], "T": [4], "H": [16], "eta": [0.0, 1.0],
             "eta_grid": [0.0], "sampling_fraction": [1.0]}
    cells = design.cross_cells(space)
    study = optuna.create_study(direction="maximize")
    for _ in range(2):
        study.enqueue_trial(cells[0], skip_if_exists=False)
    first, second = study.ask(), study.ask()
    values = {**cells[0], "sampling_fraction": 1.0}
    design.check_cross_cell(study, first.number, values, cells)
    with pytest.raises(design.NoCellLeft, match=f"trial {first.number} has this cell"):
        design.check_cross_cell(study, second.number, values, cells)
    with pytest.raises(design.NoCellLeft, match="taken"):  # a sampled, not a cross, cell
        design.check_cross_cell(study, 99, {**values, "T": 8}, cells)


def test_a_dropped_trial_is_one_info_line_not_optunas_traceback(caplog):
    """A trial without a cell fails as NoCellLeft; Optuna's warning with its traceback is
    replaced by one info line of ours, and any other failure still reaches Optuna's log."""
    import logging

    shown: list[logging.LogRecord] = []

    class Shown(logging.Handler):  # stands for Optuna's default handler (stderr)
        def emit(self, record: logging.LogRecord) -> None:
            shown.append(record)

    def objective(trial):
        trial.suggest_int("T", 1, 2)
        if trial.number == 0:
            raise design.NoCellLeft("every cross cell is taken")
        raise ValueError("a real failure")

    library = logging.getLogger("optuna")
    handler = Shown()
    library.addHandler(handler)
    try:
        study = optuna.create_study(direction="maximize")
        with caplog.at_level(logging.INFO, logger="vdiff"), design.quiet_no_cell_left():
            study.optimize(objective, n_trials=2, catch=(design.NoCellLeft, ValueError))
    finally:
        library.removeHandler(handler)
    failures = [r.getMessage() for r in shown if r.levelno >= logging.WARNING]
    assert not any("NoCellLeft" in m or "every cross cell" in m for m in failures), failures
    assert any("a real failure" in m for m in failures)  # Optuna still reports other failures
    assert "a trial without a cell of its own was dropped: every cross cell is taken" in caplog.text
    assert not handler.filters  # removed after


def test_a_cross_worker_stops_when_no_cell_waits():
    study = optuna.create_study(direction="maximize")
    study.enqueue_trial({"T": 4})

    def objective(trial):
        return float(trial.suggest_categorical("T", [4, 8]))

    # n_trials=5, but only one cell waits: the worker runs it and stops
    study.optimize(objective, n_trials=5, callbacks=[design.stop_when_no_cell_waits])
    assert [t.params for t in study.trials] == [{"T": 4}]


# ------------------------------------------------------------------------ a user's mistakes
@pytest.mark.parametrize(("extra", "named"), [
    (["--eta", "a:b"], "--eta: expected LO:HI (or one value), numbers in [0, 1], got 'a:b'"),
    (["--storage", "garbage://x"], "--storage garbage://x: cannot open it (NoSuchModuleError"),
    (["--results-dir", "{file}/sub"], "--results-dir {file}/sub: a file stands where a folder"),
    (["--episodes", "0"], "--episodes: must be >= 1, got 0"),  # not `0 or the default`
    (["--study", "nope", "--report-only"], "no study 'nope' in sqlite:///{tmp}/results/nope.db"),
], ids=["eta", "storage", "results-dir", "episodes", "report-only"])
def test_a_mistake_is_one_line_before_any_work(capsys, tmp_path, monkeypatch, extra, named):
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    monkeypatch.setattr(sweep.ModelCache, "get", None)  # nothing may train or evaluate
    argv = ["--budget", "smoke", "--results-dir", str(tmp_path / "results"),
            "--models-dir", str(tmp_path / "models"), "--trials", "1", "--T", "4", "--H", "16"]
    fill = {"file": a_file, "tmp": tmp_path}
    rc = horizon.main([*argv, *(a.format(**fill) for a in extra)])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"sweeps/horizon.py: error: {named.format(**fill)}"), err
    if "--report-only" in extra:  # refused without making the study's SQLite file
        assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


# ------------------------------------------------------------------------ storage files
SPACE = {"parameterization": ["eps", "v"], "T": [4, 8], "H": [16, 32], "eta": [0.0, 1.0],
         "eta_grid": [0.0, 0.5], "sampling_fraction": [1.0]}
SETUP = {"maze": "umaze", "budget": "smoke", "overrides": ["train.max_steps=30"],
         "space": SPACE, "episodes": None, "eval_seed": 0, "multi_objective": False,
         "cost": None}


def _ran_trial(p, t, h, eta, score, se, trained):
    """A trial as the objective stores it: full precision and attributes no report shows."""
    dists = {"parameterization": optuna.distributions.CategoricalDistribution(["eps", "v"]),
             "T": optuna.distributions.CategoricalDistribution([4, 8]),
             "H": optuna.distributions.CategoricalDistribution([16, 32]),
             "eta": optuna.distributions.FloatDistribution(0.0, 1.0)}
    return optuna.trial.create_trial(
        value=score, params={"parameterization": p, "T": t, "H": h, "eta": eta},
        distributions=dists,
        user_attrs={"score_se": se, "success_rate": 0.4567, "return_mean": 12.3,
                    "sampling_steps": t, "decision_seconds": 0.012345, "trained": trained,
                    "model": "abc"})


def _lost_study():
    """12 complete trials and a failed one, numbered as the rebuild numbers what no report
    table shows (the two lowest: the cells in (param, eta, T, H) order, then the failure).
    v's full-budget score 0.5313 rounds to 0.531, whose 95% bar (0.50445) would print 0.504
    where the report's is 0.505."""
    study = optuna.create_study(direction="maximize", study_name="lost")
    study.set_user_attr("setup", SETUP)
    scores = {("eps", 4, 32): (0.1012, 0.0811), ("eps", 8, 32): (0.30049, 0.2994),
              ("eps", 8, 16): (0.4021, 0.3987), ("v", 4, 32): (0.61234, 0.61234),
              ("v", 8, 32): (0.5313, 0.5201), ("v", 8, 16): (0.8302, 0.8299)}
    order = [("eps", 4, 32, 0.0), ("eps", 4, 32, 0.5)] + [
        (p, t, h, eta) for p, t, h in scores if (p, t) != ("eps", 4) for eta in (0.0, 0.5)]
    for p, t, h, eta in order:
        study.add_trial(_ran_trial(p, t, h, eta, scores[p, t, h][eta > 0], 0.05432 + eta / 100,
                                   trained=eta == 0.0))
    study.add_trial(optuna.trial.create_trial(state=TrialState.FAIL))
    return study


def test_a_study_rebuilt_from_its_report_writes_the_same_tables(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the rebuilt trials name their report relative to here
    results = tmp_path / "results"
    lost = _lost_study()
    argv = ["--study", "lost", "--results-dir", str(results)]
    url = storage.storage_url(horizon.parse_args(argv))
    report = reporting.write_report(lost, results, url).read_text()
    assert "| v | 0.531 | 0.505 |" in report  # from 0.5313, not 0.531

    assert horizon.main([*argv, "--rebuild-from-report", "--rebuild-note", "n"]) == 0
    assert horizon.main([*argv, "--report-only"]) == 0
    rewritten = (results / "lost.md").read_text().splitlines()
    note = [i for i, line in enumerate(rewritten) if line.startswith("This storage was rebuilt")]
    assert len(note) == 1
    assert rewritten[:note[0]] + rewritten[note[0] + 2:] == report.splitlines()

    study = optuna.load_study(study_name="lost", storage=url)
    assert study.user_attrs["setup"] == SETUP
    assert study.user_attrs["rebuilt"]["note"] == "n"
    trials, originals = study.get_trials(), lost.get_trials()
    assert [t.state for t in trials] == [t.state for t in originals]
    for old, new in zip(originals[:-1], trials[:-1], strict=True):
        assert new.params == old.params
        shown = new.user_attrs["number_recorded"]  # the best ten; the last two are not shown
        assert shown == (old.number >= 2)
        assert new.value == pytest.approx(old.value, abs=5e-4)
        if (old.params["parameterization"], old.params["T"], old.params["H"]) == ("v", 8, 32) \
                and old.params["eta"] == 0.0:  # the full-budget score, narrowed by its bar
            lo, hi = new.user_attrs["score_bounds"]
            assert (lo, hi) == (pytest.approx(0.5045 / 0.95, abs=1e-6), 0.5315)
            assert new.value == pytest.approx((lo + hi) / 2, abs=1e-6)
        elif shown:
            assert new.value == round(old.value, 3)
            assert new.user_attrs["score_se"] == round(old.user_attrs["score_se"], 3)
            assert new.user_attrs["success_rate"] == 0.46
            assert new.user_attrs["decision_seconds"] == 0.0123
            assert new.user_attrs["trained"] is old.user_attrs["trained"]
        assert new.user_attrs["rebuilt_from"] == "results/lost.md"
        assert "return_mean" not in new.user_attrs and "model" not in new.user_attrs
    # eps T4 H32: eta 0 is its cell's best (the cell table shows its SE), eta 0.5 is shown
    # only by its score
    best, other = trials[0].user_attrs, trials[1].user_attrs
    assert (best["score_se"], best["success_rate"], "trained" in best) == (0.054, 0.46, False)
    assert "score_se" not in other and "trained" not in other
    assert trials[-1].params == {} and trials[-1].user_attrs["number_recorded"] is False

    row = reporting._rows(study)[1]  # the trial no table shows whole
    assert reporting._trial_line(row).endswith(
        "| 0.081 +- not recorded | not recorded | not recorded | not recorded |")

    with pytest.raises(SystemExit, match="already; not rebuilt"):
        horizon.main([*argv, "--rebuild-from-report"])


def test_the_committed_storage_rewrites_the_committed_report(tmp_path, monkeypatch):
    # a copy at the committed path below tmp_path: the report prints the storage's URL
    committed = ROOT / "sweeps" / "results"
    db = tmp_path / "sweeps" / "results" / "umaze-halved-3k.db"
    db.parent.mkdir(parents=True)
    db.write_bytes((committed / db.name).read_bytes())
    before = db.read_bytes()
    monkeypatch.chdir(tmp_path)
    assert horizon.main(["--study", "umaze-halved-3k", "--report-only",
                         "--results-dir", str(db.parent)]) == 0
    assert (db.parent / "umaze-halved-3k.md").read_text() == \
        (committed / "umaze-halved-3k.md").read_text()
    assert db.read_bytes() == before  # --report-only leaves the committed file as it is
    study = optuna.load_study(study_name="umaze-halved-3k",
                              storage="sqlite:///sweeps/results/umaze-halved-3k.db")
    assert len(study.get_trials(states=(TrialState.COMPLETE,))) == 16
    assert [t.number for t in study.get_trials(states=(TrialState.FAIL,))] == [16]
    assert study.best_trial.number == 10 and study.best_value == 0.83


def test_compact_sqlite_frees_pages_and_leaves_a_busy_file_alone(tmp_path):
    import sqlite3

    path = tmp_path / "s.db"
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE t (x BLOB)")
    con.executemany("INSERT INTO t VALUES (?)", [(bytes(4000),)] * 50)
    con.commit()
    con.execute("DELETE FROM t")
    con.commit()
    assert con.execute("PRAGMA freelist_count").fetchone()[0] >= 49
    size = path.stat().st_size
    con.execute("BEGIN EXCLUSIVE")  # a worker in the middle of a write
    storage.compact_sqlite(f"sqlite:///{path}")
    assert path.stat().st_size == size
    con.rollback()
    con.close()
    storage.compact_sqlite(f"sqlite:///{path}")
    with sqlite3.connect(path) as con:
        assert con.execute("PRAGMA freelist_count").fetchone()[0] == 0
    assert path.stat().st_size < size / 10


def test_vdiff_sweep_is_the_same_command(capsys):
    from vdiff.cli import main

    assert main(["sweep", "--eta", "a:b"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vdiff sweep: error: --eta: expected LO:HI") and len(err.splitlines()) == 1

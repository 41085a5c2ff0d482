"""Two sweep workers on one study, as sweeps/README.md's several-workers recipe runs them: every
cell of the cross design runs once. On PostgreSQL (a throwaway cluster in a temporary folder,
initdb and pg_ctl; skipped where PostgreSQL or psycopg2 is not installed) and on the default
SQLite file (a few workers on one machine)."""

from __future__ import annotations

import argparse
import multiprocessing
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

ROOT = Path(__file__).resolve().parents[2]
PORT = 55432 + os.getpid() % 1000  # apart from any server of the machine or another run


def _pg_tool(name: str) -> str | None:
    return shutil.which(name) or next((str(p) for p in [Path("/usr/local/bin") / name,
                                                         *Path("/usr/lib/postgresql").glob(f"*/bin/{name}")]
                                       if p.is_file()), None)


@pytest.fixture
def postgres_url():
    pytest.importorskip("psycopg2")
    initdb, pg_ctl = _pg_tool("initdb"), _pg_tool("pg_ctl")
    if not (initdb and pg_ctl):
        pytest.skip("PostgreSQL (initdb, pg_ctl) is not installed")
    # not under tmp_path: pytest's folders are private to this user, and the server runs as another
    folder = Path(tempfile.mkdtemp(prefix="vdiff-pg-"))
    prefix = []
    if os.geteuid() == 0:  # the server refuses to run as root: as the postgres user
        import pwd

        try:
            user = pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("running as root and there is no postgres user to run the server")
        os.chown(folder, user.pw_uid, user.pw_gid)
        prefix = ["su", "postgres", "-s", "/bin/sh", "-c"]

    def run(*command: str) -> None:
        line = " ".join(command)
        done = subprocess.run([*prefix, line] if prefix else ["sh", "-c", line], capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 0, f"{line}: {done.stderr[-1000:]}"

    data = folder / "data"
    run(initdb, "-D", str(data), "-A", "trust", "-U", "postgres")
    run(pg_ctl, "-D", str(data), "-l", str(folder / "log"), "-w", "-o",
        f"'-p {PORT} -k {folder} -c listen_addresses='", "start")
    try:
        yield f"postgresql+psycopg2://postgres@/postgres?host={folder}&port={PORT}"
    finally:
        run(pg_ctl, "-D", str(data), "-m", "immediate", "stop")
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(params=["postgresql", "sqlite"])
def storage_url(request, tmp_path):
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'study.db'}"
    return request.getfixturevalue("postgres_url")


@pytest.mark.slow
def test_two_workers_share_one_study_and_run_each_cell_once(storage_url, tmp_path):
    argv = [sys.executable, str(ROOT / "sweeps" / "horizon.py"), "--budget", "smoke", "--study", "pg",
            "--storage", storage_url, "--sampler", "cross", "--pruner", "none", "--trials", "3",
            "--params", "v", "--T", "4,8", "--H", "16", "--eta-grid", "0", "--episodes", "2",
            "--latency-reps", "1", "--results-dir", str(tmp_path / "results"),
            "--models-dir", str(tmp_path / "models"), "data.generate_steps=5000", "train.max_steps=20",
            "train.val_every=20", "train.ckpt_every=10", "eval.episodes=2", "eval.figure=false",
            "train.num_threads=1"]
    env = {**os.environ, "VDIFF_DATA_DIR": str(tmp_path / "data"), "OMP_NUM_THREADS": "1"}
    # the dataset first, so that the two workers do not both generate it
    subprocess.run([sys.executable, "-m", "vdiff.cli", "data", "generate", "maze=umaze", "budget=smoke",
                    "data.generate_steps=5000", "--quiet"], env=env, check=True, capture_output=True)
    workers = [subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
               for _ in range(2)]
    outcomes = [w.communicate(timeout=600) for w in workers]
    assert [w.returncode for w in workers] == [0, 0], [err.strip().splitlines()[-3:] for _, err in outcomes]
    trials = optuna.load_study(study_name="pg", storage=storage_url).get_trials()
    done = [t for t in trials if t.state == TrialState.COMPLETE]
    cells = sorted((t.params["parameterization"], t.params["T"], t.params["H"]) for t in done)
    assert cells == [("v", 4, 16), ("v", 8, 16)]  # the cross design's two cells, each once
    assert (tmp_path / "results" / "pg.md").is_file()


def _open(url: str, results) -> None:
    from vdiff.sweeps.storage import open_storage

    try:
        open_storage(argparse.Namespace(heartbeat=60, storage=url), url)
        results.put("ok")
    except Exception as err:  # noqa: BLE001 - reported to the parent
        results.put(f"{type(err).__name__}: {err}")


def test_workers_opening_a_new_sqlite_storage_together_all_succeed(tmp_path):
    """Without the lock beside the file, two of three rounds of three processes lose the
    race to create Optuna's tables ("table studies already exists")."""
    ctx = multiprocessing.get_context("fork")  # the test module is not importable by name
    for round_ in range(4):
        url = f"sqlite:///{tmp_path / f'new{round_}.db'}"
        results = ctx.Queue()
        workers = [ctx.Process(target=_open, args=(url, results)) for _ in range(3)]
        for w in workers:
            w.start()
        for w in workers:
            w.join(timeout=120)
        assert sorted(results.get(timeout=5) for _ in workers) == ["ok"] * 3
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [f"new{r}.db" for r in range(4)] + [f"new{r}.db.lock" for r in range(4)])

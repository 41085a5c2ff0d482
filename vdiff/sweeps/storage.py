"""Where a study lives: its RDB storage (a SQLite file beside the report, or any SQLAlchemy
URL several workers share), opened with heartbeats, created once, compacted when done."""

from __future__ import annotations

import argparse
import contextlib
import logging
import sqlite3
import time
import warnings
from pathlib import Path
from typing import Any

import optuna

from vdiff.locks import exclusive
from vdiff.sweeps.design import make_sampler

log = logging.getLogger("vdiff.sweeps")

def storage_url(args: argparse.Namespace) -> str:
    return args.storage or f"sqlite:///{args.results_dir / args.study}.db"


def sqlite_file(url: str) -> Path | None:
    """The database file of a SQLite URL; None for another database, one in memory, or a
    URL that does not parse."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        parsed = make_url(url)
    except ArgumentError:
        return None
    if not parsed.drivername.startswith("sqlite") or parsed.database in (None, "", ":memory:"):
        return None
    return Path(parsed.database)


def shown_url(url: str) -> str:
    """The URL for the report: without its password; a SQLite file relative to the working
    directory when it lies below it; a URL that does not parse as given."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        parsed = make_url(url)
    except ArgumentError:
        return url
    if parsed.drivername.startswith("sqlite") and parsed.database:
        path = Path(parsed.database).resolve()
        if path.is_relative_to(Path.cwd()):
            return f"sqlite:///{path.relative_to(Path.cwd())}"
    return parsed.render_as_string(hide_password=True)


@contextlib.contextmanager
def _creation_lock(url: str):
    """While Optuna creates its tables: the SQLite file's lock (``<file>.lock``); nothing for
    a server database, or where the folder cannot hold a lock (Optuna then says why)."""
    path = sqlite_file(url)
    with contextlib.ExitStack() as stack:
        if path is not None:
            with contextlib.suppress(OSError):
                stack.enter_context(exclusive(path.with_name(path.name + ".lock")))
        yield


def open_storage(args: argparse.Namespace, url: str) -> optuna.storages.RDBStorage:
    """The study's RDB storage; a URL that cannot be opened (an unknown dialect, a database
    driver that is not installed, a SQLite file that cannot be made) is one ValueError."""
    from sqlalchemy.exc import IntegrityError, ProgrammingError, SQLAlchemyError

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        # A trial whose worker was killed stops beating; the next trial start fails it and
        # enqueues it again with the same parameters (its model resumes from its checkpoint).
        retry = optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=2)
        # Workers started together on a new server database all create Optuna's tables; all
        # but one fail on the server's catalog (PostgreSQL: a duplicate key) and find them on
        # a second try.
        # a second try. SQLite has no such catalog (the loser's CREATE TABLE fails outright),
        # so workers of one SQLite file take turns through a lock file beside it.
        for attempt in range(4):
            try:
                with _creation_lock(url):
                    return optuna.storages.RDBStorage(
                        url, heartbeat_interval=args.heartbeat, grace_period=3 * args.heartbeat,
                        heartbeat_stale_trial_callback=retry)
            except (IntegrityError, ProgrammingError) as err:  # the tables' creation raced
                failure = err
                time.sleep(0.5 + attempt)
            except (SQLAlchemyError, ImportError) as err:
                failure = err
                break
        flag = "--storage" if args.storage else "storage"
        why = str(failure).splitlines()[0] if str(failure) else ""
        raise ValueError(f"{flag} {shown_url(url)}: cannot open it "
                         f"({failure.__class__.__name__}: {why})") from None


def open_study(args: argparse.Namespace, setup: dict[str, Any] | None) -> optuna.Study:
    """Create or load the study (``load_if_exists``); ``setup=None`` loads an existing one
    and refuses (ValueError) a study that does not exist, making no SQLite file for it."""
    url = storage_url(args)
    if setup is None:
        path = sqlite_file(url)
        if path is not None and not path.is_file():
            raise ValueError(f"no study {args.study!r} in {shown_url(url)}: the file does "
                             "not exist")
        try:
            return optuna.load_study(study_name=args.study, storage=open_storage(args, url))
        except KeyError:
            raise ValueError(f"no study {args.study!r} in {shown_url(url)}") from None
    storage = open_storage(args, url)
    sampler = make_sampler(args.sampler, setup["space"], args.seed)
    pruner: optuna.pruners.BasePruner = optuna.pruners.NopPruner()
    if args.pruner == "median" and not args.multi_objective:  # Optuna prunes single objectives
        pruner = optuna.pruners.MedianPruner(n_startup_trials=args.startup_trials)
    directions = ["maximize", "minimize"] if args.multi_objective else ["maximize"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study = optuna.create_study(storage=storage, study_name=args.study, sampler=sampler,
                                    pruner=pruner, directions=directions, load_if_exists=True)
    if args.seed is not None and study.trials:
        # A seeded sampler would start its sequence again and repeat the first trials.
        study.sampler = make_sampler(args.sampler, setup["space"], args.seed + len(study.trials))
    known = study.user_attrs.get("setup")
    if known is None:
        study.set_user_attr("setup", setup)
    elif known != setup:
        diff = sorted(k for k in set(known) | set(setup) if known.get(k) != setup.get(k))
        raise SystemExit(f"study {args.study!r} in {shown_url(url)} was made with other settings "
                         f"({', '.join(diff)}: {[known.get(k) for k in diff]}); "
                         "use those, or another --study")
    return study


def compact_sqlite(url: str) -> None:
    """VACUUM a SQLite storage, so the committed file holds no free pages. Skipped while
    another worker holds the file (it compacts it when it ends)."""
    path = sqlite_file(url)
    if path is None:
        return
    try:
        with contextlib.closing(sqlite3.connect(path, timeout=1)) as con:
            con.execute("VACUUM")
    except sqlite3.OperationalError as err:
        log.info("%s not compacted: %s", path, err)

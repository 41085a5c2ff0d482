"""Table I of the paper, reproduced: every column trained and evaluated by vdiff.

    vdiff reproduce-table [mazes=umaze,...] [budget=cpu] [seeds=3] [force=true] [key=value ...]
    make reproduce-table MAZES=umaze BUDGET=cpu SEEDS=3 FORCE=1

The columns are data, ``conf/table/paper.yaml`` (``vdiff.config.table``): each says how it
is produced. A *cell* is one (column, maze, seed). Diffuser and VD eta=0 are trainings
(``vdiff.training.train.train``; their ``eval.json`` is the final open-loop evaluation over
the budget's ``eval.final_episodes``). The columns that ``depend`` on VD eta=0 evaluate its
model of the same seed with their own overrides: eta=0.5 samples it with the other
posterior variance (eta is read by the sampler only; with ``diffusion.vlb_term`` on it
weighs the loss, and the column then trains its own model), VD+MPPI+Replan plans with the
paper's procedure (``planner=paper``: candidates scored in the simulator, privileged), the
dynamics+map and learned-scorer columns with the ``mppi`` preset. MPPI, CQL and IQL are
``vdiff.baselines.run.run_baseline`` (MPPI's seed is its sampling seed).

The modules: ``cells`` (resolving a cell: config, hash, folder, record, release),
``records`` (the committed records), ``run`` (making cells, the whole table, checking the
releases), ``format`` (the table's markdown / CSV / JSON), ``dryrun`` and ``cli``.

Each finished cell writes its *record*, ``results/records/<budget>/<maze>/<column>/seed<k>.json``
(committed): the sha256 of its resolved config (``config_hash``), the config itself, the
commit, the seeds, every episode's return, wall times, threads and the model it evaluated.
The table is a function of the records alone, so ``table_only=true`` rebuilds it on any
machine. Every trained cell's model is *released* to
``releases/<budget>/<maze>/<column>/seed<k>.safetensors`` (``vdiff.release``: EMA weights,
normalizer, config; no optimizer state), committed beside the records: a cell with no record
but a matching release evaluates it instead of training, and ``from_released=true`` evaluates
every recorded cell's model again and compares the returns with the record.

A cell whose record has the same hash is served from it; failing that, an ``eval.json``
that a finished run already left in its folder (``vdiff train``, ``vdiff baseline``) is
adopted when its config resolves the same. The hash is of what the result depends on, by
the roles the schema declares (``vdiff.config.roles``): the model and its evaluation, not
labels or where and how fast a run goes (folders, progress bars, thread counts, device,
logging and checkpoint intervals). Results from another commit are reused and their commit is shown;
``force=true`` evaluates again (training resumes from the run's checkpoint: a finished
training is not repeated; delete its folder to retrain).

Runs are never written while another process is at work in their folder (a live training
or baseline run holds the folder's writer lock, ``vdiff.locks``): such a cell is reported
as running elsewhere and left for a later invocation. Cells this process works on are locked
(``filelock``), so several invocations (e.g. one per column, scripts/gpu_table.sh) can
share a run dir; a cell another invocation is making is left for after the rest, so the
same command started twice splits its cells.
"""

from vdiff.reproduce.cells import (
    COLUMN_KEYS,
    COLUMNS,
    RECORDS,
    Cell,
    Options,
    config_hash,
    resolve_cell,
    resolve_cells,
)
from vdiff.reproduce.format import build_table, format_markdown, write_table
from vdiff.reproduce.records import adoptable, cached_record, make_record
from vdiff.reproduce.released import from_released
from vdiff.reproduce.run import obtain, reproduce_table

__all__ = [
    "COLUMNS",
    "COLUMN_KEYS",
    "RECORDS",
    "Cell",
    "Options",
    "adoptable",
    "build_table",
    "cached_record",
    "config_hash",
    "format_markdown",
    "from_released",
    "make_record",
    "obtain",
    "reproduce_table",
    "resolve_cell",
    "resolve_cells",
    "write_table",
]

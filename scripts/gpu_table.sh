#!/usr/bin/env bash
# Table I's U-Maze columns on one GPU in under 15 minutes, in the same format as
# `make reproduce-table` (results/gpu/table.md, .csv, .json; cells cached in runs/gpu/).
#
#   scripts/gpu_table.sh                  # or: make gpu-table
#   SEEDS=2 JOB_MINUTES=13 scripts/gpu_table.sh
#
# It stops at once, before any work, when torch sees no CUDA GPU. Then it runs five jobs
# side by side: Diffuser, VD eta=0 (the `gpu` budget, conf/budget/gpu.yaml: 7-minute
# training cap) followed by VD eta=0.5 and VD+MPPI+Replan on its checkpoint, MPPI, CQL and
# IQL (their `cpu` settings on the GPU and the machine's cores; CQL / IQL capped at 8 minutes). The
# first job to need the U-Maze dataset generates it (about 30 s) while the others wait.
# Each job is killed after JOB_MINUTES; a column it did not finish says "not run" in the
# table, and a rerun picks up what is cached. Logs: results/gpu/logs/<job>.log.
# GPU_TABLE_BUDGET=smoke runs the same jobs on the smoke budget (no GPU needed), to check
# the script itself.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PY:-.venv/bin/python}
[ -x "$PY" ] || PY=$(command -v python3)
SEEDS=${SEEDS:-1}
RUN_DIR=${RUN_DIR:-runs/gpu}
OUT_DIR=${OUT_DIR:-results/gpu}
JOB_MINUTES=${JOB_MINUTES:-13}
BUDGET=${GPU_TABLE_BUDGET:-gpu}
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}
table() { "$PY" -m vdiff.cli reproduce-table budget="$BUDGET" mazes=umaze seeds="$SEEDS" \
            run_dir="$RUN_DIR" "$@"; }

start=$(date +%s)
# 1. Fail fast: configs resolve, a CUDA device is there (exit 2 with one line otherwise).
if ! table dry_run=true out_dir="$OUT_DIR"; then
  echo "gpu_table.sh: stopped before any work (see the line above)" >&2
  exit 2
fi
mkdir -p "$OUT_DIR/logs"

# 2. The columns side by side; the cache makes them one table (VD's job evaluates its
#    checkpoint for VD eta=0.5 and VD+MPPI after training it).
declare -A jobs=([diffuser]="diffuser" [vd]="vd vd_eta05 vd_mppi"
                 [mppi]="mppi" [cql]="cql" [iql]="iql")
declare -A pids=()
for name in "${!jobs[@]}"; do
  columns=${jobs[$name]// /,}
  timeout --signal=INT --kill-after=30 "${JOB_MINUTES}m" \
    "$PY" -m vdiff.cli reproduce-table budget="$BUDGET" mazes=umaze seeds="$SEEDS" \
      run_dir="$RUN_DIR" out_dir="$OUT_DIR/logs/$name" quiet=true columns="$columns" \
      >"$OUT_DIR/logs/$name.log" 2>&1 &
  pids[$name]=$!
done
failed=0
for name in "${!pids[@]}"; do
  if wait "${pids[$name]}"; then echo "job $name: done"
  else rc=$?; failed=1; echo "job $name: exit $rc (see $OUT_DIR/logs/$name.log)"; fi
done

# 3. The table of every column from the cache (nothing is trained or evaluated here).
table table_only=true quiet=true out_dir="$OUT_DIR"
echo "gpu_table.sh: $(( ($(date +%s) - start) / 60 )) minutes; table in $OUT_DIR/table.md"
exit $failed

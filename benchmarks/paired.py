"""The paired difference of two evaluations of the same episodes, in normalized score.

    .venv/bin/python benchmarks/paired.py A.json B.json

A and B are result records (results/records/...) or `vdiff eval --json` outputs made with
the same maze, episodes and evaluation seed, so episode k is the same start and goal in
both. Prints each one's score and success rate and mean(A - B) per episode with its
standard error: the "paired" numbers of docs/usage.md and results/.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from vdiff.envs.maps import get_maze  # noqa: E402
from vdiff.evaluation.scores import standard_error  # noqa: E402


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: benchmarks/paired.py A.json B.json", file=sys.stderr)
        return 2
    (a, b) = [json.loads(Path(p).read_text()) for p in argv]
    for key in ("maze", "episodes", "eval_seed"):
        if a.get(key) != b.get(key):
            print(f"benchmarks/paired.py: {key} differs ({a.get(key)!r} vs {b.get(key)!r}): "
                  "not the same episodes", file=sys.stderr)
            return 2
    spec = get_maze(a["maze"])
    diff = (np.asarray(a["returns"], float) - np.asarray(b["returns"], float)) / (spec.ref_max - spec.ref_min)
    for path, d in zip(argv, (a, b), strict=True):
        print(f"{path}: {d['score_mean']:.3f} ± {d['score_se']:.3f}, success "
              f"{np.mean(np.asarray(d['returns']) > 0):.2f}")
    print(f"paired A - B: {diff.mean():+.3f} ± {standard_error(diff):.3f} over {diff.size} episodes")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

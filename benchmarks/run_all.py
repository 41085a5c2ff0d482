"""`make bench`: every benchmark, one after the other (speed targets live here, not in tests)."""

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHES = [
    ["bench_data.py"],
    ["bench_model.py", "--quick"],
    ["bench_planning.py", "--mazes", "umaze", "medium", "large"],
    ["bench_eval.py"],
    ["time_to_score.py"],
]


def main() -> int:
    failed = 0
    for cmd in BENCHES:
        print(f"\n=== {' '.join(cmd)} ===", flush=True)
        failed += subprocess.run([sys.executable, str(HERE / cmd[0]), *cmd[1:]]).returncode != 0
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

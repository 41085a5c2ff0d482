"""The halved-horizon study's command (its code: ``vdiff/sweeps/horizon.py``; also ``vdiff
sweep``). ``python sweeps/horizon.py --help`` lists the options; sweeps/README.md shows runs."""

import sys

from vdiff.sweeps.horizon import main

if __name__ == "__main__":
    sys.exit(main())

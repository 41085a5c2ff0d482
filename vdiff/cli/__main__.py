import sys

from vdiff.cli import main

sys.exit(main())

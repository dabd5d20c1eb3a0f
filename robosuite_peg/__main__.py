"""``python -m robosuite_peg`` = the ``robosuite-peg`` command."""

import sys

from robosuite_peg.cli import main

if __name__ == "__main__":
    sys.exit(main())

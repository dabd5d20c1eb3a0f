"""``python -m robosuite_peg.cli`` (as ``python -m robosuite_peg``)."""

import sys

from robosuite_peg.cli import main

sys.exit(main())

"""``python -m offboard.cli``: the same as the ``offboard`` command."""

import sys

from offboard.cli import main

sys.exit(main())

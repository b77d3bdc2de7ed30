"""``python -m offboard.cli``: the same as the ``offboard`` command."""

import sys

from offboard.cli import main

if __name__ == "__main__":  # not when a worker process (spawn) imports the main module again
    sys.exit(main())

"""``python -m bayesmotion``: the ``bayesmotion`` command."""

import sys

from bayesmotion.cli.main import main

if __name__ == "__main__":
    sys.exit(main())

"""``python -m lawn_swipt`` is ``lawn-swipt``."""

import sys

from lawn_swipt.cli import main

if __name__ == "__main__":
    sys.exit(main())

"""``python -m lawn_swipt.cli`` is ``lawn-swipt``."""

import sys

from lawn_swipt.cli import main

sys.exit(main())

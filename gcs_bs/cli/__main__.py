"""``python -m gcs_bs.cli`` is ``lawn-swipt``."""

import sys

from gcs_bs.cli import main

sys.exit(main())

"""``python -m gcs_bs`` runs the base-station process."""

import sys

from gcs_bs.main import main

sys.exit(main())

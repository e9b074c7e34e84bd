"""``python -m gcs_bs`` runs the base-station process."""

import sys

from gcs_bs.main import main

if __name__ == "__main__":  # not when the controller worker (spawn) re-imports this module
    sys.exit(main())

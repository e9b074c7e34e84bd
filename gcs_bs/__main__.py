"""``python -m gcs_bs`` runs the base-station process."""

import sys

from gcs_bs.main import main

if __name__ == "__main__":  # importing the module (a tool, a multiprocessing spawn) runs nothing
    sys.exit(main())

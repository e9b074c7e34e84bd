"""``python -m uas_sim`` runs one vehicle process."""

import sys

from uas_sim.main import main

sys.exit(main())

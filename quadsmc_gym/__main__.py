"""``python -m quadsmc_gym`` is the ``quadsmc`` command."""

import sys

from quadsmc_gym.cli import main

sys.exit(main())

"""Allow ``python -m pneu_teleop`` as a synonym of ``pneu-teleop``."""

import sys

from pneu_teleop.cli import main

sys.exit(main())

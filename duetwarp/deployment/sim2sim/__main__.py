"""python -m duetwarp.deployment.sim2sim: see duetwarp.deployment.sim2sim.main."""

import sys

from duetwarp.deployment.sim2sim import main

sys.exit(main())

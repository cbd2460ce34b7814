"""``python -m acrobot_ocp.cli``: the same as the ``acrobot-ocp`` command."""

import sys

from . import main

sys.exit(main())

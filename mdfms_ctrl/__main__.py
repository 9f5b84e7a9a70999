"""``python -m mdfms_ctrl``: the same as the ``mdfms-ctrl`` command."""

import sys

from .cli import main

sys.exit(main())

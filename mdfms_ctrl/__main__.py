"""``python -m mdfms_ctrl``: the same as the ``mdfms-ctrl`` command."""

from .cli import run

run()

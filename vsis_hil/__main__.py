"""``python -m vsis_hil`` is the ``vsis-hil`` command."""

import sys

from vsis_hil.cli import main

sys.exit(main())

"""``python -m riemcubic``: the same as the ``riemcubic`` command."""

import sys

from riemcubic.cli import main

sys.exit(main())

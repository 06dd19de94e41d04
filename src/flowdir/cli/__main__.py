"""``python -m flowdir.cli``: the same as the ``flowdir`` command."""

import sys

from . import main

sys.exit(main())

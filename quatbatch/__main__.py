"""``python -m quatbatch``: the same as the ``quatbatch`` command."""

import sys

from .cli import main

sys.exit(main())

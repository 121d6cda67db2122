"""``python -m pipeline.cli``: the ``ppc`` command."""

import sys

from pipeline.cli import main

sys.exit(main())

"""``python -m fdi_bench``: the ``fdi-bench`` command."""

import sys

from fdi_bench.cli import main

sys.exit(main())

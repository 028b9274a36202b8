"""``python -m fdi_bench``: the ``fdi-bench`` command."""

import sys

try:
    from fdi_bench.cli import main
except KeyboardInterrupt:  # Ctrl-C in its first tenth of a second: no traceback either
    sys.stderr.write("fdi-bench: interrupted\n")
    sys.exit(130)

sys.exit(main())

"""A plug-in module that ends the program when imported."""

import sys

sys.exit(3)

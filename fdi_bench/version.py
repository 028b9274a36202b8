"""The package's version: written here alone (the record keys use it), importable without
side effects (``fdi_bench/__init__.py`` points numba at its cache dir on import)."""

__version__ = "0.1.0"

"""Imported once by the fork server (:data:`fdi_bench.processes.PRELOAD`): numba's
compiler is set up there, so that every process forked from it (pool workers, contestant
processes) starts with it ready instead of setting it up again (about 0.25 s each on the
reference machine, some 30 processes in a default run). Kernels still load from the disk
cache in each process; only the compiler's one-time setup is shared, and the plants'
kernel modules are imported there once, bound to the package's cache."""

from __future__ import annotations


def _set_up() -> None:
    try:
        from numba import njit

        njit(cache=False)(lambda x: x + 1.0)(1.0)
        from fdi_bench.sim.plant import import_plant_kernels

        import_plant_kernels()
    except Exception:  # a fork server must start whatever happens here
        pass


def _non_dumpable() -> None:
    """The fork server holds the package's code and forks every worker and contestant:
    no process of the same user may read or write its memory (nor its children's, who keep
    the flag) through /proc."""
    from fdi_bench.sandbox.containment import non_dumpable

    non_dumpable()


_non_dumpable()
_set_up()

"""One BLAS thread per process, the same in every layout of a run.

OpenBLAS splits a product differently with more threads, which changes the last bits of the
formation synthesis; a process-per-node run (whose children get one thread, see
:func:`mtt_bringup.orchestration.run_environment`) would then differ from the headless engine and
the in-process layout from the first reconfiguration on. The commands call :func:`pin` before
anything imports numpy. A value the caller set is kept, and the
children inherit it, so every process still agrees.

This module imports nothing but ``os``: importing it does not load numpy.
"""

from __future__ import annotations

import os

#: Variables that set the thread count of the BLAS builds numpy and scipy may use.
VARIABLES = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS')


def pin(env=None) -> None:
    """Set every :data:`VARIABLES` entry the caller has not set to ``'1'`` in ``env`` (default ``os.environ``).

    Only effective before numpy is first imported in this process (for ``os.environ``).
    """
    env = os.environ if env is None else env
    for name in VARIABLES:
        env.setdefault(name, '1')

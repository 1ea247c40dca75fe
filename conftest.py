"""Loaded before every other conftest: fix the BLAS threading before numpy is imported.

The process-per-node tests compare child processes (one BLAS thread each) with this process
to the last bit; see :mod:`sim_world.blas_threads`.
"""

from sim_world import blas_threads

blas_threads.pin()

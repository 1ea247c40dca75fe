#!/usr/bin/env python3
"""Run a sweep of headless runs on Dask (:mod:`mtt_bringup.commands.sweep`; installed also as ``sweep``)."""

import sys

from mtt_bringup.commands.sweep import main

if __name__ == '__main__':
    sys.exit(main())

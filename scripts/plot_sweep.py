#!/usr/bin/env python3
"""Figures and claim table of a sweep (:mod:`mtt_bringup.commands.plot_sweep`; installed also as ``plot_sweep``)."""

import sys

from mtt_bringup.commands.plot_sweep import main

if __name__ == '__main__':
    sys.exit(main())

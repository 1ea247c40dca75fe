#!/usr/bin/env python3
"""Soak the team and report its memory over time (:mod:`mtt_bringup.commands.soak`); not part of ``make test``."""

import sys

from mtt_bringup.commands.soak import main

if __name__ == '__main__':
    sys.exit(main())

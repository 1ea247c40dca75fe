#!/usr/bin/env python3
"""Inspect an MCAP recording of a run (:mod:`mtt_bringup.commands.inspect_bag`; installed also as ``inspect_bag``)."""

import sys

from mtt_bringup.commands.inspect_bag import main

if __name__ == '__main__':
    sys.exit(main())

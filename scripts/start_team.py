#!/usr/bin/env python3
"""Start the ROS 2 team and run it (:mod:`mtt_bringup.commands.start_team`; installed also as ``start_team``)."""

import sys

from mtt_bringup.commands.start_team import main

if __name__ == '__main__':
    sys.exit(main())

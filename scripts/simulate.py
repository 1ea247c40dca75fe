#!/usr/bin/env python3
"""Run the whole team headless, without ROS (:mod:`mtt_bringup.commands.simulate`; installed also as ``simulate``)."""

import sys

from mtt_bringup.commands.simulate import main

if __name__ == '__main__':
    sys.exit(main())

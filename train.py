#!/usr/bin/env python3
"""APT-Warp entry point: ``python train.py --task NAME [options]``; ``--help`` lists the tasks."""

import sys

from apt_warp.cli import main

if __name__ == "__main__":
    sys.exit(main())

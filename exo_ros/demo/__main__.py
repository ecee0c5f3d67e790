"""``python -m exo_ros.demo``: the same as ``exo-demo``."""

import sys

from exo_ros.demo.cli import main

sys.exit(main())

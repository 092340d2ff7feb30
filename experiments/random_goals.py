"""Random reachable goals from a checkout: same as the installed ``jaxhybrid random-goals``."""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from jaxhybrid.cli import main  # noqa: E402

if __name__ == "__main__":
    main(["random-goals", *sys.argv[1:]])

"""``python -m flockenv ...``: the same command line as ``flockenv ...``."""

import sys

from flockenv.app.cli import main

if __name__ == "__main__":
    sys.exit(main())

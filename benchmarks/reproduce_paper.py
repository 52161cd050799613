"""Reproduce the paper's Figs. 5-8 and its 6-10 m claim: ``python benchmarks/reproduce_paper.py [--quick]``.

The same as ``flockenv reproduce``; arguments are passed through (``--out DIR``,
``--seeds K``, experiment ids).
"""

import sys

from flockenv.app.cli import main

if __name__ == "__main__":
    sys.exit(main(["reproduce", *sys.argv[1:]]))

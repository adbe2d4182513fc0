"""`python -m vlmsearch`: the same command line as the `vlmsearch` script."""

import sys

from vlmsearch.cli import main

if __name__ == "__main__":
    sys.exit(main())

"""``python -m pipeline``: the headless batch entry (same options as ``sispo --batch``)."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], batch_only=True))

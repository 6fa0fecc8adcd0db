"""``python -m amsipd.cli``: the same as the ``amsipd`` console script."""

import sys

from . import main

sys.exit(main())

"""The test tier: `make test-fast` sets AMSIPD_TEST_TIER=fast (the inner loop), `make test` runs
the whole depth. Property tests draw fewer examples in the fast tier."""

import os

FAST = os.environ.get("AMSIPD_TEST_TIER") == "fast"


def examples(n: int) -> int:
    """Hypothesis examples: ``n`` in the whole suite, a tenth (at least 50) in the fast tier."""
    return max(50, n // 10) if FAST else n

"""The hostile tests' own measuring stick: the peak RSS that hostile.cli
reports is the CLI's, not the test process's."""

from __future__ import annotations

import numpy as np

from hostile import assert_clean_error, cli


def test_peak_rss_is_the_clis_own_not_its_parents() -> None:
    # The test process grows by 600 MiB first: a measure that folded the
    # parent's high-water mark in (wait4's ru_maxrss after a fork) reads
    # above it.
    ballast = np.ones(600 * 2**20 // 8)
    res = cli("bench", "--frames", "0")
    assert_clean_error(res, "--frames")
    assert 10 < res.max_rss_mb < 500, res.max_rss_mb
    del ballast

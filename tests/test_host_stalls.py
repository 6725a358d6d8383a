"""The host-stall skip counter (tests/host_stalls.py) fails a run with too many such skips."""

import os
from pathlib import Path

import pytest

from host_stalls import MAX_HOST_STALL_SKIPS

TEST_FILE = """
import pytest

@pytest.mark.parametrize("i", range({n}))
def test_realtime(i):
    pytest.skip("host stall: dcu: no valid sample for 20 ticks")

def test_other():
    pytest.skip("no browser")
"""


@pytest.mark.parametrize("n,rc", [(MAX_HOST_STALL_SKIPS, 0), (MAX_HOST_STALL_SKIPS + 1, 1)])
def test_too_many_host_stall_skips_fail_the_run(pytester, monkeypatch, n, rc):
    here = str(Path(__file__).parent)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([here, os.environ.get("PYTHONPATH", "")]))
    pytester.makepyfile(test_stalls=TEST_FILE.format(n=n))
    result = pytester.runpytest_subprocess("-p", "host_stalls", "-p", "no:cacheprovider")
    assert result.ret == rc
    result.stdout.fnmatch_lines([f"host-stall skips: {n} (*{MAX_HOST_STALL_SKIPS} allowed)*"])
    result.assert_outcomes(skipped=n + 1)

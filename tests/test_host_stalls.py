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


def _summary(*faults, codes=(0, 0, 0)):
    return {"faults": [{"t": t, "source": src, "reason": reason} for t, src, reason in faults],
            "distributed": {"exit_codes": dict(zip(("rig", "scu", "dcu"), codes))}}


def test_a_watchdog_or_a_runaway_before_the_fault_is_a_host_stall_and_anything_else_is_not():
    from hil_runs import skip_if_host_stalled

    watchdog = (1.2, "scu", "location link: no valid location for 20 periods")
    runaway = (1.6, "dcu", "runaway: E_loop 6.087 J > hil.limits.energy_J 5.909 J; bodies frozen")
    for faults, t_before, runaway_before in (((watchdog,), 2.5, None), ((runaway,), 2.5, None), ((runaway,), 10.0, 2.0)):
        with pytest.raises(pytest.skip.Exception, match="host stall"):
            skip_if_host_stalled(_summary(*faults), t_before, runaway_before)
    # no skip: after the injected fault, a runaway where the test's own latency may cause it, a
    # sensor fault, a crashed unit
    skip_if_host_stalled(_summary(watchdog), 1.0)
    skip_if_host_stalled(_summary(runaway), 10.0, runaway_before=0.3)
    skip_if_host_stalled(_summary((0.5, "dcu", "sensor: NaN sample; bodies frozen")), 2.5)
    skip_if_host_stalled(_summary(watchdog, codes=(0, 0, -9)), 2.5)

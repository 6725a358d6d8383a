"""The atomic flags of sdhs.loops.sync: their semantics, and a hand-over between two threads."""

import os
import threading

import numpy as np
import pytest
from numba import njit

from sdhs.loops.sync import compare_swap, load_acquire, spin_pause, store_release


@njit(cache=True)
def _ops(a):
    out = np.zeros(6, dtype=np.int64)
    store_release(a, 2, 41)
    out[0] = load_acquire(a, 2)
    out[1] = compare_swap(a, 2, 41, 7)  # swaps: returns the old value
    out[2] = a[2]
    out[3] = compare_swap(a, 2, 41, 9)  # does not: returns the value found
    out[4] = a[2]
    spin_pause()
    out[5] = a[1]  # untouched neighbour
    return out


def test_load_store_and_compare_swap():
    a = np.full(4, -5, dtype=np.int64)
    assert list(_ops(a)) == [41, 41, 7, 7, 7, -5]
    assert list(a) == [-5, -5, 7, -5]


def test_flags_take_only_int64_vectors():
    @njit
    def bad(a):
        return load_acquire(a, 0)

    with pytest.raises(Exception, match="1-D int64"):
        bad(np.zeros(3))


@njit(cache=True, nogil=True)
def _producer(flag, data, n, max_spins):
    """Fill data with k and publish k (flag[0] = k), for k = 1..n, each after the consumer has
    taken the previous (flag[0] back to 0). Returns the last k published, or -k on a wait
    longer than max_spins."""
    for k in range(1, n + 1):
        spins = 0
        while load_acquire(flag, 0) != 0:
            spin_pause()
            spins += 1
            if spins > max_spins:
                return -k
        for i in range(data.shape[0]):
            data[i] = float(k)
        store_release(flag, 0, k)
    return n


@njit(cache=True, nogil=True)
def _consumer(flag, data, n, max_spins, bad):
    """Wait for k = 1..n, count the entries of data that are not k, hand back (flag[0] = 0)."""
    for k in range(1, n + 1):
        spins = 0
        while load_acquire(flag, 0) != k:
            spin_pause()
            spins += 1
            if spins > max_spins:
                return -k
        for i in range(data.shape[0]):
            if data[i] != float(k):
                bad[0] += 1
        store_release(flag, 0, 0)
    return n


@njit(cache=True, nogil=True)
def _claimer(ctl, n, out, me):
    """Claim tickets 0..n-1 from ctl[0] with compare-and-swap; out[ticket] = me for each won."""
    got = 0
    while True:
        t = load_acquire(ctl, 0)
        if t >= n:
            return got
        if compare_swap(ctl, 0, t, t + 1) == t:
            out[t] = me
            got += 1


def _two_cpus():
    try:
        return len(os.sched_getaffinity(0)) >= 2
    except AttributeError:
        return False


@pytest.mark.skipif(not _two_cpus(), reason="needs two CPUs (the threads wait without sleeping)")
def test_release_acquire_hand_over_between_threads():
    """20000 hand-overs of a 1000-value array: the consumer always sees the whole array the
    producer wrote before its release (no stale value), and both see every flag change."""
    n, max_spins = 20000, 1 << 26
    flag = np.zeros(8, dtype=np.int64)
    data = np.zeros(1000)
    bad = np.zeros(1, dtype=np.int64)
    res = {}
    t = threading.Thread(target=lambda: res.setdefault("c", _consumer(flag, data, n, max_spins, bad)))
    t.start()
    res["p"] = _producer(flag, data, n, max_spins)
    t.join(timeout=60)
    assert not t.is_alive()
    assert res == {"p": n, "c": n}
    assert bad[0] == 0


@pytest.mark.skipif(not _two_cpus(), reason="needs two CPUs (the threads wait without sleeping)")
def test_compare_swap_gives_each_ticket_to_one_thread():
    """Two threads race for 200000 tickets: each is won exactly once."""
    n = 200_000
    ctl = np.zeros(8, dtype=np.int64)
    out = np.full(n, -1, dtype=np.int64)
    res = {}
    t = threading.Thread(target=lambda: res.setdefault(1, _claimer(ctl, n, out, 1)))
    t.start()
    res[0] = _claimer(ctl, n, out, 0)
    t.join(timeout=60)
    assert not t.is_alive()
    assert res[0] + res[1] == n
    assert (out >= 0).all()  # every ticket won
    assert np.count_nonzero(out == 0) == res[0] and np.count_nonzero(out == 1) == res[1]

"""calibration.parallel.thread_map: the order, the errors and the threads it uses."""

from __future__ import annotations

import threading

import pytest

from armcal.calibration import parallel


def test_results_come_in_the_order_of_the_items_on_other_threads(monkeypatch):
    monkeypatch.setattr(parallel, "cores", lambda: 2)
    gate = threading.Barrier(2, timeout=5)     # both items must run at once, or this times out

    def work(k):
        if k < 2:
            gate.wait()
        return k * k, threading.current_thread().name

    out = parallel.thread_map(work, range(6), name="t-map")
    assert [v for v, _ in out] == [k * k for k in range(6)]
    assert all(name.startswith("t-map") for _, name in out)
    assert not [t for t in threading.enumerate() if t.name.startswith("t-map")]   # none left behind


def test_one_worker_or_one_item_runs_in_the_calling_thread(monkeypatch):
    monkeypatch.setattr(parallel, "cores", lambda: 4)
    me = threading.current_thread().name
    assert parallel.thread_map(lambda _: threading.current_thread().name, [0]) == [me]
    assert parallel.thread_map(lambda _: threading.current_thread().name, [0, 1], workers=1) == [me, me]


def test_an_error_in_an_item_is_raised():
    def work(k):
        if k == 3:
            raise ValueError("item 3")
        return k

    with pytest.raises(ValueError, match="item 3"):
        parallel.thread_map(work, range(5), workers=2)

"""Tests of the fork-safe background worker thread."""

import os
import pickle
import threading

import pytest

from perception.background import BackgroundThread


def test_the_call_runs_on_another_thread_and_returns_its_result():
    worker = BackgroundThread("test-worker")
    name = worker.submit(lambda: threading.current_thread().name).result(timeout=10)
    assert name.startswith("test-worker") and name != threading.current_thread().name
    with pytest.raises(ZeroDivisionError):
        worker.submit(lambda: 1 / 0).result(timeout=10)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_a_forked_process_gets_a_worker_thread_of_its_own():
    worker = BackgroundThread("test-fork")
    assert worker.submit(sum, [1, 2]).result(timeout=10) == 3  # the parent's thread is started
    pid = os.fork()
    if pid == 0:  # the child: the parent's thread does not exist here
        try:
            os._exit(0 if worker.submit(sum, [2, 3]).result(timeout=10) == 5 else 1)
        except BaseException:
            os._exit(2)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0


def test_a_pickled_copy_starts_a_thread_of_its_own():
    worker = BackgroundThread("test-pickle")
    worker.submit(sum, [1]).result(timeout=10)
    copy = pickle.loads(pickle.dumps(worker))
    assert copy.name == "test-pickle" and copy.submit(sum, [4, 5]).result(timeout=10) == 9

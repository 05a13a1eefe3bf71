"""The deferred-result primitive: due at its install count, started lazily on whatever executor the
owner has, blocking only while due and unfinished, computed in the caller when the pool fails, saved
as its inputs and submitted again after a restore; and it imports without torch."""

from __future__ import annotations

import subprocess
import sys
import threading
from concurrent.futures import Future
from pathlib import Path

import pytest

from teacher_service.state import pack_state, unpack_state
from teacher_service.teachers.deferred import Deferred, DeferredTeacher, InlineExecutor, InstallWaits

ROOT = Path(__file__).resolve().parents[2]


def _double(x):
    return 2 * x


class BrokenExecutor:
    def submit(self, fn, *args):
        future: Future = Future()
        future.set_exception(RuntimeError("pool is gone"))
        return future


class RefusingExecutor:
    def submit(self, fn, *args):
        raise RuntimeError("cannot schedule new futures after shutdown")


class CountingExecutor:
    """Runs calls inline, counting them."""

    def __init__(self) -> None:
        self.calls = 0

    def submit(self, fn, *args):
        self.calls += 1
        return InlineExecutor().submit(fn, *args)


class GatedExecutor:
    """Runs each call on a thread that waits for ``release``, so its future stays unfinished until then."""

    def __init__(self) -> None:
        self.release = threading.Event()

    def submit(self, fn, *args):
        future: Future = Future()

        def run():
            self.release.wait(10)
            future.set_result(fn(*args))

        threading.Thread(target=run, daemon=True).start()
        return future


def test_due_at_its_install_count_and_restored_from_its_state():
    step = Deferred(_double)
    step.submit((21,), install_at=5, tag="t")  # not started: no executor yet
    assert step.pending and not step.due(4) and step.due(5)
    restored = Deferred(_double)
    restored.load(unpack_state(pack_state(step.state())))
    assert restored.tag == "t" and restored.install_at == 5 and restored.due(5)
    assert restored.take(BrokenExecutor()) == 42  # the pool failed it: computed in the caller
    assert not restored.pending and restored.state() is None
    with pytest.raises(RuntimeError, match="already pending"):
        step.submit((1,), 6)
    restored.load(None)
    assert not restored.pending


def test_an_executor_that_refuses_the_call_is_not_an_error():
    step = Deferred(_double)
    step.submit((4,), install_at=1, executor=RefusingExecutor())
    assert step.take(RefusingExecutor()) == 8


def test_it_starts_once_on_the_first_executor_it_is_polled_with():
    executor = CountingExecutor()
    step = Deferred(_double)
    step.submit((3,), install_at=2)
    assert executor.calls == 0
    step.poll(executor)
    step.poll(executor)
    assert executor.calls == 1
    other = CountingExecutor()
    assert step.take(other) == 6 and other.calls == 0  # the started future is the one taken
    eager = Deferred(_double)
    eager.submit((5,), install_at=2, executor=executor)
    assert executor.calls == 2
    step.poll(executor)  # nothing pending: nothing submitted
    assert executor.calls == 2


def test_it_blocks_only_while_due_within_the_count_and_unfinished():
    gated = GatedExecutor()
    step = Deferred(_double)
    step.submit((10,), install_at=7, executor=gated)
    assert step.blocking(6, gated) is None  # not due yet
    future = step.blocking(7, gated)
    assert future is not None and not future.done()
    gated.release.set()
    future.result(10)
    assert step.blocking(7, gated) is None  # finished: nothing to wait for
    assert step.take(gated) == 20


def test_take_times_its_wait_into_the_owners_record():
    waits = InstallWaits()
    step = Deferred(_double, waits)
    step.submit((1,), install_at=0, executor=InlineExecutor())
    step.take(InlineExecutor())
    assert waits.installs == 1 and Deferred(_double).waits is not waits


class Owner(DeferredTeacher):
    """The smallest owner: an episode count, an executor and one deferred computation."""

    def __init__(self, executor) -> None:
        self.episodes = 0
        self.fit_executor = executor
        self.deferred = Deferred(_double)


def test_a_teacher_s_blocking_result_looks_ahead_from_its_episode_count():
    gated = GatedExecutor()
    owner = Owner(gated)
    assert owner.blocking_result(100) is None  # nothing pending
    owner.episodes = 10
    owner.deferred.submit((2,), install_at=13)  # lazily: blocking_result starts it on the owner's executor
    assert owner.blocking_result(2) is None
    future = owner.blocking_result(3)
    assert future is not None and not future.done()
    gated.release.set()
    assert owner.take_deferred() == 4


def test_the_primitive_imports_without_torch():
    script = """
import sys
class NoTorch:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ImportError("No module named 'torch'")
sys.meta_path.insert(0, NoTorch())
from teacher_service.teachers.deferred import Deferred, InlineExecutor
d = Deferred(abs)
d.submit((-3,), 0)
assert d.take(InlineExecutor()) == 3
assert "torch" not in sys.modules
"""
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr

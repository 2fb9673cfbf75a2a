"""The plant guard on a fake clock: every way a driver fails is a counted fault, never an
exception; the fail-safe action; reconnection with backoff; the log agrees with the counts."""

from __future__ import annotations

import math
import threading
from typing import Any

import pytest

from dualrate.runtime.plant_guard import (
    FAULT_KINDS,
    GuardedPlant,
    backoff_schedule,
    fault_kind,
)
from dualrate.runtime.plant_io import PlantIOError
from dualrate.runtime.plant_worker import WorkerThread

DEADLINE = 0.025


class Wall:
    """A fake monotonic clock that the fake drivers advance."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Device:
    """A fake driver: ``fail`` (an exception) is raised by the next calls while set; ``slow``
    wall seconds pass in each call; ``reading`` is what a read returns."""

    def __init__(self, wall: Wall) -> None:
        self.wall = wall
        self.fail: BaseException | None = None
        self.open_fails = 0
        self.slow = 0.0
        self.reading: Any = (0.1, (0.1, 0.0))
        self.writes: list[float] = []
        self.opened: list[float] = []
        self.closed = 0

    def _io(self) -> None:
        self.wall.t += self.slow
        if self.fail is not None:
            raise self.fail

    def read(self, now: float) -> Any:
        self._io()
        return self.reading

    def write(self, u: float, now: float) -> None:
        self._io()
        self.writes.append(u)

    def open(self) -> None:
        self.opened.append(self.wall.t)
        if self.open_fails:
            self.open_fails -= 1
            raise PlantIOError("disconnected", "connection refused")

    def close(self) -> None:
        self.closed += 1


def guarded(fail_safe: str = "hold") -> tuple[GuardedPlant, Device, Wall, list[str]]:
    wall = Wall()
    dev = Device(wall)
    lines: list[str] = []
    g = GuardedPlant(
        dev, deadline=DEADLINE, fail_safe=fail_safe, mono=wall, log=lines.append, n_state=2
    )
    return g, dev, wall, lines


@pytest.mark.parametrize(
    ("exc", "kind"),
    [
        (PlantIOError("timeout", "no answer"), "timeout"),
        (PlantIOError("status", "BadCommunicationError"), "status"),
        (PlantIOError("disconnected", "link down"), "disconnected"),
        (PlantIOError("weird", "?"), "error"),
        (ZeroDivisionError("division by zero"), "error"),
        (ConnectionResetError(), "disconnected"),
        (TimeoutError(), "timeout"),
    ],
)
@pytest.mark.parametrize("op", ["read", "write"])
def test_a_failing_call_is_a_counted_fault(exc: Exception, kind: str, op: str) -> None:
    g, dev, _, lines = guarded()
    dev.fail = exc
    result = g.read(0.0) if op == "read" else g.write(0.5, 0.0)
    assert result in (None, False)
    assert g.in_fault and g.faults[kind] == 1 and sum(g.faults.values()) == 1
    assert len(lines) == 1 and f"plant fault at {op}" in lines[0]


@pytest.mark.parametrize(
    "reading",
    [
        (math.nan, (0.0, 0.0)),
        (0.1, (0.1, math.inf)),
        (0.1, (0.1, 0.0, 0.0)),
        ("high", (0.1, 0.0)),
        (0.1, None),
        None,
    ],
)
def test_a_bad_reading_is_an_error_fault(reading: Any) -> None:
    g, dev, _, _ = guarded()
    dev.reading = reading
    assert g.read(0.0) is None
    assert g.faults["error"] == 1 and g.missing == 1


def test_output_only_reading_with_no_state_is_good() -> None:
    g, dev, _, _ = guarded()
    dev.reading = (0.2, ())
    assert g.read(0.0) == (0.2, ())


def test_a_call_past_the_deadline_is_a_timeout() -> None:
    g, dev, _, lines = guarded()
    dev.slow = DEADLINE * 1.2
    assert g.read(0.0) is None
    assert g.faults["timeout"] == 1
    assert "read took 30.0 ms > 25.0 ms" in lines[0]
    assert g.read_s == pytest.approx([DEADLINE * 1.2], abs=1e-12)


def test_io_times_are_recorded_per_call() -> None:
    g, dev, _, _ = guarded()
    dev.slow = 0.002
    for i in range(5):
        g.write(0.1 * i, 0.1 * i)
        g.read(0.1 * i)
    st = g.stats()
    assert st["io"]["read_ms"]["n"] == st["io"]["write_ms"]["n"] == 5
    assert st["io"]["write_ms"]["max"] == pytest.approx(2.0, abs=1e-9)
    assert sum(st["plant_faults"].values()) == 0 and set(st["plant_faults"]) == set(FAULT_KINDS)


def test_in_the_fault_state_the_device_is_left_alone_until_the_retry() -> None:
    g, dev, wall, _ = guarded()
    dev.fail = PlantIOError("disconnected", "gone")
    g.write(0.3, 0.0)
    dev.fail = None
    wall.t = 0.05  # before the first retry (0.1 s)
    assert g.write(0.4, 0.1) is False and g.read(0.1) is None
    assert dev.writes == [] and dev.opened == []
    wall.t = 0.1
    assert g.write(0.5, 0.2) is True
    assert dev.closed == 1 and dev.opened == [0.1] and dev.writes == [0.5]


def test_reconnection_attempts_follow_the_backoff_schedule() -> None:
    g, dev, wall, lines = guarded()
    dev.fail = PlantIOError("disconnected", "gone")
    g.read(0.0)
    dev.fail = None
    dev.open_fails = 6
    while not dev.opened or len(dev.opened) < 7:
        wall.t = round(wall.t + 0.001, 9)
        g.read(wall.t)
    waits = [b - a for a, b in zip([0.0, *dev.opened], dev.opened, strict=False)]
    assert waits == pytest.approx(backoff_schedule(0.1, 2.0, 7), abs=1.5e-3)
    assert not g.in_fault and g.attempts == 7
    assert len(lines) == 2 and "attempt 7" in lines[1]


def test_the_backoff_starts_again_at_the_next_fault() -> None:
    g, dev, wall, _ = guarded()
    for start in (0.0, 10.0):
        wall.t = start
        dev.fail = PlantIOError("timeout", "no answer")
        g.read(start)
        dev.fail = None
        wall.t = start + 0.1
        assert g.read(start + 0.1) is not None
    assert dev.opened == pytest.approx([0.1, 10.1])


@pytest.mark.parametrize(("fail_safe", "first"), [("hold", 0.7), ("zero", 0.0)])
def test_fail_safe_action_when_the_device_is_back(fail_safe: str, first: float) -> None:
    g, dev, wall, lines = guarded(fail_safe)
    g.write(0.2, 0.0)
    dev.fail = PlantIOError("disconnected", "gone")
    g.write(0.5, 0.1)
    dev.fail = None
    wall.t = 0.2
    g.write(0.7, 0.2)
    assert dev.writes[:2] == [0.2, first]
    assert dev.writes[-1] == 0.7 and g.u_written == 0.7
    assert [u for _, u in g.events] == dev.writes  # the writes that reached the device
    assert ("fail-safe 0" in lines[-1]) == (fail_safe == "zero")


def test_hold_writes_nothing_during_the_fault() -> None:
    g, dev, wall, _ = guarded("hold")
    g.write(0.2, 0.0)
    dev.fail = PlantIOError("status", "BadOutOfService")
    for i in range(1, 50):  # the failed reconnections too write nothing
        wall.t = 0.01 * i
        g.write(0.5, 0.01 * i)
    assert dev.writes == [0.2] and g.u_written == 0.2


def test_counts_agree_with_the_log_and_the_changes() -> None:
    g, dev, wall, lines = guarded()
    kinds = ["timeout", "status", "disconnected", "status"]
    for i, kind in enumerate(kinds):
        wall.t = float(i)
        dev.fail = PlantIOError(kind, "x")
        g.read(float(i))
        dev.fail = None
        wall.t = i + 0.5
        g.read(i + 0.5)
    st = g.stats()
    enters = [c for c in st["plant_fault_changes"] if c["change"] == "enter"]
    assert [c["kind"] for c in enters] == kinds
    assert sum(st["plant_faults"].values()) == len(enters) == sum("plant fault" in s for s in lines)
    assert st["plant_faults"]["status"] == 2
    assert sum("plant back" in s for s in lines) == 4 == st["plant_reconnect_attempts"]


def test_a_failing_close_does_not_stop_the_reconnection() -> None:
    g, dev, wall, _ = guarded()

    def bad_close() -> None:
        raise OSError("already closed")

    dev.close = bad_close  # type: ignore[method-assign]
    dev.fail = PlantIOError("disconnected", "gone")
    g.read(0.0)
    dev.fail = None
    wall.t = 0.1
    assert g.read(0.1) is not None


def test_a_driver_without_open_is_retried_by_its_next_call() -> None:
    wall = Wall()

    class Bare:
        n = 0

        def read(self, now: float) -> tuple[float, tuple[float, ...]]:
            self.n += 1
            if self.n == 1:
                raise RuntimeError("glitch")
            return 0.0, ()

        def write(self, u: float, now: float) -> None:
            pass

    g = GuardedPlant(Bare(), deadline=DEADLINE, mono=wall)
    assert g.read(0.0) is None
    wall.t = 0.1
    assert g.read(0.1) == (0.0, ())
    assert g.faults["error"] == 1


def test_bad_arguments_name_the_field() -> None:
    wall = Wall()
    with pytest.raises(ValueError, match="timeout"):
        GuardedPlant(Device(wall), deadline=0.0)
    with pytest.raises(ValueError, match="fail_safe"):
        GuardedPlant(Device(wall), deadline=0.1, fail_safe="drop")


def test_fault_kind_of_an_unknown_plant_io_error_is_error() -> None:
    assert fault_kind(PlantIOError("flaky", "x")) == "error"


def test_worker_thread_gives_up_on_a_call_that_hangs() -> None:
    """A driver call that never returns: the runner raises a timeout, and the next call
    runs on a fresh thread (the stuck one is left behind)."""
    release = threading.Event()
    w = WorkerThread()
    with pytest.raises(PlantIOError, match="timeout"):
        w(release.wait, 0.02)
    assert w(lambda: 7, 5.0) == 7
    release.set()


def test_worker_thread_hands_back_the_driver_s_exception() -> None:
    def boom() -> None:
        raise PlantIOError("status", "BadNodeIdUnknown")

    with pytest.raises(PlantIOError, match="status"):
        WorkerThread()(boom, 5.0)


def test_a_reconnection_attempt_takes_at_most_the_deadline_as_a_whole() -> None:
    g, dev, wall, _ = guarded("zero")
    dev.fail = PlantIOError("disconnected", "gone")
    g.read(0.0)
    dev.fail = None
    wall.t = 0.1

    def slow_open() -> None:
        wall.t += DEADLINE * 0.8  # the open alone is in time, the fail-safe write is not

    dev.open = slow_open  # type: ignore[method-assign]
    dev.slow = DEADLINE * 0.3
    assert g.read(0.1) is None and g.in_fault
    assert g.faults["disconnected"] == 1 and sum(g.faults.values()) == 1


def test_the_rest_reading_has_its_own_limit_and_raises() -> None:
    g, dev, _, lines = guarded()
    dev.slow = DEADLINE * 4
    assert g.rest_reading(1.0) == (0.1, (0.1, 0.0))
    dev.reading = (math.nan, ())
    with pytest.raises(PlantIOError, match="not finite"):
        g.rest_reading(1.0)
    assert not g.in_fault and lines == []

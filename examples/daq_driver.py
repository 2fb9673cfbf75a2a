"""A plant driver of your own: the shape of a serial or DAQ-card driver for ``dualrate local``.

Run from this folder (or with it on ``PYTHONPATH``)::

    dualrate local --plant-io python:daq_driver:DaqDriver --scenario experiment ...

``dualrate local`` builds ``DaqDriver(scenario)``, calls ``open()``, then ``write(u, now)`` and
``read(now)`` on the loop's deadlines, and ``close()`` at the end. A call that raises, or takes
longer than the deadline, is a counted fault: the loop goes on (docs/runtime.md, "Your own
plant driver").

The card speaks a line protocol over a port with ``write(bytes)`` and ``readline()``, as
``serial.Serial("/dev/ttyUSB0", 115200, timeout=0.02)`` does. So that this file runs as it
is, the port is :class:`LoopbackCard`, a stand-in that answers from the scenario's plant
integrated in real time; for a real card, open your port in :meth:`DaqDriver.open` instead.
"""

from __future__ import annotations

from dualrate.runtime.plant_io import PlantIOError, SimulatedPlant
from dualrate.scenarios import Scenario

COUNTS_PER_M = 100_000
"""Encoder counts per metre of the cart (1e-5 m per count)."""
DAC_FULL_SCALE = 2047
"""DAC code of +1 c.a.u. (12-bit signed)."""


class LoopbackCard:
    """The stand-in card: ``P?`` -> ``P <counts>``, ``U <code>`` -> ``OK``, ``ID?`` -> its name.

    It integrates the scenario's plant, so it needs the loop's time (``now``, scenario s); a
    real card has its own clock and no such attribute.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.plant = SimulatedPlant(scenario.plant())
        self.now = 0.0
        self._reply = b""

    def write(self, data: bytes) -> None:
        cmd = data.decode("ascii").strip()
        if cmd == "ID?":
            self._reply = b"LOOPBACK-CARD 1.0\n"
        elif cmd == "P?":
            y = self.plant.read(self.now)[0]
            self._reply = f"P {round(y * COUNTS_PER_M):+d}\n".encode("ascii")
        elif cmd.startswith("U "):
            self.plant.write(int(cmd[2:]) / DAC_FULL_SCALE, self.now)
            self._reply = b"OK\n"
        else:
            self._reply = b"ERR unknown command\n"

    def readline(self) -> bytes:
        reply, self._reply = self._reply, b""
        return reply  # b"": no answer (a serial port's timeout)

    def close(self) -> None:
        pass


class DaqDriver:
    """Position from an encoder channel, drive to a DAC channel, over a line protocol.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario (what ``dualrate local`` passes): here only its plant, for the
        stand-in card, and its sensor (this card gives the position, not the state).
    """

    def __init__(self, scenario: Scenario) -> None:
        if scenario.sensor.measures != "output":
            raise ValueError('this card reads the position only: use [sensor] measures = "output"')
        self.scenario = scenario
        self.port: LoopbackCard | None = None

    def open(self) -> None:
        """Connect and check that the card answers."""
        self.port = LoopbackCard(self.scenario)  # a real card: serial.Serial(...)
        if not self._ask("ID?", 0.0).startswith("LOOPBACK-CARD"):
            raise PlantIOError("disconnected", "the card did not identify itself")

    def close(self) -> None:
        if self.port is not None:
            self.port.close()
            self.port = None

    def _ask(self, cmd: str, now: float) -> str:
        if self.port is None:
            raise PlantIOError("disconnected", "the port is not open")
        self.port.now = now  # the stand-in's clock only
        self.port.write(cmd.encode("ascii") + b"\n")
        reply = self.port.readline().decode("ascii").strip()
        if not reply:
            raise PlantIOError("timeout", f"no answer to {cmd!r}")
        if reply.startswith("ERR"):
            raise PlantIOError("status", reply)
        return reply

    def read(self, now: float) -> tuple[float, tuple[float, ...]]:
        """The position in m (no state: the sensor measures the output)."""
        reply = self._ask("P?", now)
        if not reply.startswith("P "):
            raise PlantIOError("status", f"unexpected answer {reply!r}")
        return int(reply[2:]) / COUNTS_PER_M, ()

    def write(self, u: float, now: float) -> None:
        """The action in c.a.u., clipped to the DAC's range."""
        code = max(-DAC_FULL_SCALE, min(DAC_FULL_SCALE, round(u * DAC_FULL_SCALE)))
        if self._ask(f"U {code:+d}", now) != "OK":
            raise PlantIOError("status", "the card refused the drive")

"""The digital twin: an OPC UA server that runs the scenario's real plant in real time.

:class:`Twin` serves, for each axis, the documented nodes (docs/runtime.md, "Plant I/O
over OPC UA") in namespace 2 (``urn:dualrate:twin``, registered right after the two
standard namespaces): the position ``y`` (Double, m, read-only), the action ``u`` (Double,
c.a.u., writable) and the state ``x`` (array of Double, read-only). A single axis named
``""`` has the plain ids ``ns=2;s=dualrate.y``, ``dualrate.u``, ``dualrate.x``; an axis
named ``a`` has ``dualrate.a.y``, ``dualrate.a.u``, ``dualrate.a.x`` (a two-axis twin:
``dualrate.x.*`` and ``dualrate.y.*``).

Each axis is a :class:`~dualrate.runtime.plant_io.SimulatedPlant`: exact ZOH integration
between writes. A write takes effect at the instant the server handles it; the position and
the state are not refreshed on a timer but computed at the instant the server handles each
Read (asyncua's value callbacks), so a reader without subscription gets the plant's exact
value at that instant: the only gap to the plant at the client's own sampling instant is the
request's transit, a fraction of the read round trip. Scenario time runs through
:class:`~dualrate.runtime.clock.ScaledClock` (``time_scale`` wall s per scenario s); its 0
is the first write of any axis (the plant rests until then, and a plant at rest does not
depend on when it rests), which a local makes at its own scenario time 0.

The twin logs one row per write, ``t,u,y,wall`` (with an ``axis`` column after ``t`` when
there are several axes): scenario time, the action written, the position at that instant,
and the instant on the host's monotonic clock (``time.monotonic``, shared by the processes
of one host: a local's ``mono_start`` places the writes on its own scenario time), flushed
row by row.

The ids are :func:`dualrate.scenarios.plant_io.node_ids`'s.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any, cast
from urllib.parse import urlsplit

from asyncua import Server, ua

from dualrate.plant import Plant
from dualrate.runtime.clock import ScaledClock
from dualrate.runtime.plant_io import SimulatedPlant
from dualrate.scenarios.plant_io import node_ids

logging.getLogger("asyncua").addHandler(logging.NullHandler())

NAMESPACE_URI = "urn:dualrate:twin"
"""The twin's namespace; registered after the two standard ones, so its index is 2."""


def parse_url(url: str, field: str = "--listen") -> tuple[str, int]:
    """``(host, port)`` of ``opc.tcp://HOST:PORT``; ``ValueError`` naming ``field`` otherwise."""
    parts = urlsplit(url)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != "opc.tcp" or not parts.hostname or port is None:
        raise ValueError(f"{field}: {url!r} is not opc.tcp://HOST:PORT")
    return parts.hostname, port


class _Axis:
    """One plant behind its three nodes, and its log rows."""

    def __init__(self, name: str, plant: Plant) -> None:
        self.name = name
        self.sim = SimulatedPlant(plant)
        self.ids = tuple(ua.NodeId.from_string(s) for s in node_ids(name))
        self.reads = 0


class Twin:
    """The twin server on a thread of its own (its asyncio loop): start, serve, stop.

    Parameters
    ----------
    axes : sequence of (str, Plant)
        The axes' names (``""`` for the single axis) and real plants.
    listen : str
        ``opc.tcp://HOST:PORT`` to bind (port 0: any free port; :attr:`url` tells which).
    time_scale : float
        Wall seconds per scenario second.
    log : path or None
        CSV of the writes (``t,u,y,wall``; ``t,axis,u,y,wall`` with several axes).
    certificate, private_key : str or None
        With both, the server offers only Basic256Sha256 with SignAndEncrypt.

    Examples
    --------
    >>> from dualrate.plant import Plant
    >>> twin = Twin([("", Plant.from_tf([6.3], [1.0, 17.7, 0.0]))])
    >>> twin.start().startswith("opc.tcp://127.0.0.1:")
    True
    >>> twin.stop()
    """

    def __init__(
        self,
        axes: Sequence[tuple[str, Plant]],
        *,
        listen: str = "opc.tcp://127.0.0.1:0",
        time_scale: float = 1.0,
        log: str | Path | None = None,
        certificate: str | None = None,
        private_key: str | None = None,
    ) -> None:
        names = [a for a, _ in axes]
        if not names or len(set(names)) != len(names) or ("" in names and len(names) > 1):
            raise ValueError("axes: one unnamed axis, or several with distinct names")
        self.host, self.port = parse_url(listen)
        self.clock = ScaledClock(time_scale, start=float("nan"))
        self.axes = [_Axis(name, plant) for name, plant in axes]
        self.certificate, self.private_key = certificate, private_key
        self._log_path = log
        self._log: IO[str] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.url: str | None = None

    # -- scenario time ---------------------------------------------------------------------
    def now(self) -> float:
        """Scenario time; 0 until the first write."""
        t = self.clock.now()
        return t if t == t else 0.0  # nan before the first write

    def _on_write(self, axis: _Axis, value: Any) -> None:
        wall = self.clock.mono()
        if self.clock.start != self.clock.start:
            self.clock.start = wall
        t = self.clock.to_scenario(wall)
        u = float(value.Value.Value)
        y = axis.sim.read(t)[0]
        axis.sim.write(u, t)
        if self._log is not None:
            axis_col = [axis.name] if len(self.axes) > 1 else []
            cols = [f"{t:.9f}", *axis_col, repr(u), repr(y), f"{wall:.9f}"]
            self._log.write(",".join(cols) + "\n")
            self._log.flush()

    def _value(self, axis: _Axis, state: bool) -> ua.DataValue:
        y, x = axis.sim.read(self.now())
        axis.reads += 1
        v = (
            ua.Variant(list(x), ua.VariantType.Double)
            if state
            else ua.Variant(y, ua.VariantType.Double)
        )
        return ua.DataValue(v)

    # -- the server ------------------------------------------------------------------------
    async def _serve(self) -> None:
        server = Server()
        await server.init()
        server.set_endpoint(f"opc.tcp://{self.host}:{self.port}")
        server.set_server_name("dualrate twin")
        if self.certificate is not None and self.private_key is not None:
            server.set_security_policy([ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt])
            await server.load_certificate(self.certificate)
            await server.load_private_key(self.private_key)
        else:
            server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
        idx = await server.register_namespace(NAMESPACE_URI)
        if idx != 2:
            raise RuntimeError(f"the twin's namespace got index {idx}, not 2")
        folder = await server.nodes.objects.add_object(
            ua.NodeId.from_string("ns=2;s=dualrate"), ua.QualifiedName("dualrate", idx)
        )
        aspace = server.iserver.aspace
        for axis in self.axes:
            y_id, u_id, x_id = axis.ids
            n = len(axis.sim.x)
            for nid, init in ((y_id, 0.0), (x_id, [0.0] * n)):
                await folder.add_variable(
                    nid, ua.QualifiedName(str(nid.Identifier), idx), init, ua.VariantType.Double
                )
            u = await folder.add_variable(
                u_id, ua.QualifiedName(str(u_id.Identifier), idx), 0.0, ua.VariantType.Double
            )
            await u.set_writable()
            aspace.set_attribute_value_callback(
                y_id, ua.AttributeIds.Value, lambda *_, a=axis: self._value(a, False)
            )
            aspace.set_attribute_value_callback(
                x_id, ua.AttributeIds.Value, lambda *_, a=axis: self._value(a, True)
            )

            def setter(node: Any, attr: Any, value: Any, a: _Axis = axis) -> None:
                node.attributes[attr].value = value
                self._on_write(a, value)

            aspace.set_attribute_value_setter(u_id, ua.AttributeIds.Value, cast(Any, setter))
        await server.start()
        try:
            bs = server.bserver
            self.url = f"opc.tcp://{self.host}:{bs.port if bs is not None else self.port}"
            self._stop = asyncio.Event()
            self._ready.set()
            await self._stop.wait()
        finally:
            await server.stop()

    def _main(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._serve())
        except BaseException as exc:  # reported by start(), or dropped after stop()
            self._error = exc
        finally:
            self._ready.set()
            loop.close()

    def start(self, timeout: float = 30.0) -> str:
        """Serve from a thread; returns :attr:`url` once the server listens. A server that
        cannot start raises ``OSError`` (e.g. the port is taken) or ``RuntimeError``."""
        if self._log_path is not None:
            self._log = open(self._log_path, "w")
            self._log.write("t,axis,u,y,wall\n" if len(self.axes) > 1 else "t,u,y,wall\n")
            self._log.flush()
        self._thread = threading.Thread(target=self._main, name="dualrate-twin", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout) or self.url is None:
            self.stop()
            if isinstance(self._error, OSError):
                raise self._error
            raise RuntimeError(f"the twin did not start: {self._error!r}")
        return self.url

    def stop(self, timeout: float = 5.0) -> None:
        """Stop serving and close the log; idempotent."""
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(stop.set)
            except RuntimeError:
                pass  # the loop closed meanwhile
        if self._thread is not None:
            self._thread.join(timeout)
        if self._log is not None:
            self._log.close()
            self._log = None

    @property
    def writes(self) -> int:
        """Writes handled so far, all axes."""
        return sum(len(a.sim.events) for a in self.axes)

    @property
    def reads(self) -> int:
        """Reads of ``y`` or ``x`` handled so far, all axes."""
        return sum(a.reads for a in self.axes)

"""The local side's plant over OPC UA: :class:`OpcUaPlant`, a
:class:`~dualrate.runtime.plant_io.PlantIO`.

It reads the position from one node and writes the action to another (the node ids of
:class:`~dualrate.scenarios.plant_io.PlantIOConfig`, by default ``ns=2;s=dualrate.y`` and
``ns=2;s=dualrate.u``), and reads the state node only when the sensor measures the state.
A read is one Read request for all its nodes, a write one Write request of the Value
attribute alone (a Double, no timestamps, which any server accepts). A write returns once
its request is sent (the action takes effect when the server handles it); its answer is
checked by the next request, so a refused write fails that request.

The asyncua client runs on an event loop of its own that is driven in the caller's thread
(``run_until_complete`` per request): a request costs no hand-over to another thread, so
its latency is the server's answer plus the encoding, and the real-time priority of the
local's loop covers the I/O too. The client's background tasks (its health probe) advance
while a request runs, which is every fast period.

Every failure is a :class:`~dualrate.runtime.plant_io.PlantIOError`: ``timeout`` (no answer
within ``timeout`` wall seconds), ``status`` (a bad OPC UA status code), ``disconnected``
(the connection is gone or cannot be made) or ``error`` (anything else).

Examples
--------
>>> from dualrate.scenarios.plant_io import PlantIOConfig
>>> plant = OpcUaPlant(PlantIOConfig(kind="opcua", url="opc.tcp://127.0.0.1:9"), timeout=0.05)
>>> try:
...     plant.read(0.0)
... except PlantIOError as exc:
...     print(exc.kind)
disconnected
"""

from __future__ import annotations

import asyncio
import atexit
import logging
import os
import sys
import time
from collections.abc import Iterable
from typing import Any

from asyncua import Client, ua
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256
from asyncua.ua.ua_binary import struct_from_binary

from dualrate.runtime.plant_io import PlantIOError
from dualrate.scenarios.plant_io import PlantIOConfig

# asyncua logs its warnings (a refused write, a teardown on a dead link) through logging; the
# faults reach the caller as PlantIOError, so nothing of it goes to stderr unless configured.
logging.getLogger("asyncua").addHandler(logging.NullHandler())

NO_SECURITY = "dualrate local: OPC UA without security (no --opcua-cert/--opcua-key)"
"""The stderr line of a connection without certificate and key."""

OPEN_TIMEOUT = 3.0
"""Wall seconds :meth:`OpcUaPlant.open` may take at most (beyond a longer ``timeout``)."""

CLOSE_TIMEOUT = 0.5
"""Wall seconds :meth:`OpcUaPlant.close` waits for the server to close the session."""

WATCHDOG = 60.0
"""Seconds between asyncua's own health probes of the connection."""

_LINK_CODES = {
    ua.StatusCodes.BadConnectionClosed,
    ua.StatusCodes.BadSecureChannelClosed,
    ua.StatusCodes.BadSessionClosed,
    ua.StatusCodes.BadSessionIdInvalid,
    ua.StatusCodes.BadServerNotConnected,
    ua.StatusCodes.BadShutdown,
    ua.StatusCodes.BadCommunicationError,
    ua.StatusCodes.BadNotConnected,
}
"""Status codes that mean the link is gone rather than the request refused."""


def _node(text: str, field: str) -> ua.NodeId:
    try:
        return ua.NodeId.from_string(text)
    except Exception:  # asyncua raises several kinds on a malformed id
        raise ValueError(
            f"{field}: {text!r} is not an OPC UA node id (e.g. ns=2;s=dualrate.y)"
        ) from None


def _kind(exc: BaseException) -> str:
    """The :class:`PlantIOError` kind of an exception raised by a request."""
    if isinstance(exc, TimeoutError):  # asyncio.TimeoutError is TimeoutError (3.11)
        return "timeout"
    if isinstance(exc, ua.UaStatusCodeError):
        return "disconnected" if exc.code in _LINK_CODES else "status"
    if isinstance(exc, (ConnectionError, OSError, EOFError)):
        return "disconnected"
    return "error"


def _check(status: ua.StatusCode | None, what: str) -> None:
    if status is not None and not status.is_good():
        kind = "disconnected" if status.value in _LINK_CODES else "status"
        raise PlantIOError(kind, f"{what}: {status.name}")


def _uri_of(certificate: str) -> str | None:
    """The application URI (a URI subject alternative name) of a PEM or DER certificate."""
    from cryptography import x509

    data = open(certificate, "rb").read()
    cert = (
        x509.load_pem_x509_certificate(data)
        if data.lstrip().startswith(b"-----")
        else x509.load_der_x509_certificate(data)
    )
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return None
    uris = san.get_values_for_type(x509.UniformResourceIdentifier)
    return uris[0] if uris else None


class OpcUaPlant:
    """The plant behind an OPC UA server.

    Parameters
    ----------
    config : PlantIOConfig
        ``url`` (``opc.tcp://HOST:PORT``, required), the node ids, and ``certificate`` and
        ``private_key`` for the policy Basic256Sha256 with SignAndEncrypt.
    measures : {"output", "state"}
        What the sensor carries: with ``"state"`` a read also reads ``x_node`` (an array of
        Double); with ``"output"`` the state read is ``()``.
    timeout : float
        Wall seconds a read or a write may take before it fails as ``timeout``.

    Attributes
    ----------
    events : list of (float, float)
        ``(now, u)`` of every write sent, in order.
    """

    def __init__(self, config: PlantIOConfig, *, measures: str = "output", timeout: float) -> None:
        if not config.url or not config.url.startswith("opc.tcp://"):
            raise ValueError("url: an OPC UA server's opc.tcp://HOST:PORT is required")
        if measures not in ("output", "state"):
            raise ValueError("measures: must be 'output' or 'state'")
        if not timeout > 0:
            raise ValueError("timeout: must be positive")
        for field, path in (
            ("certificate", config.certificate),
            ("private_key", config.private_key),
        ):
            if path is not None and not os.path.isfile(path):
                raise ValueError(f"{field}: file {path!r} does not exist")
        self.config = config
        self.url = config.url
        self.measures = measures
        self.timeout = float(timeout)
        self._y = _node(config.y_node, "y_node")
        self._u = _node(config.u_node, "u_node")
        self._read_nodes = [self._y] + (
            [_node(config.x_node, "x_node")] if measures == "state" else []
        )
        self._loop: asyncio.AbstractEventLoop | None = None
        self._client: Client | None = None
        self._told = False
        self._pending: list[tuple[asyncio.Future[Any], float]] = []  # writes, their deadlines
        self.events: list[tuple[float, float]] = []

    # -- connection ------------------------------------------------------------------------
    def open(self) -> None:
        """Connect (again: a previous connection is dropped first); raises
        :class:`PlantIOError` (``disconnected`` when no server answers) within
        ``max(timeout, OPEN_TIMEOUT)`` seconds."""
        self.close()
        cfg = self.config
        if cfg.certificate is None and not self._told:
            print(NO_SECURITY, file=sys.stderr, flush=True)
            self._told = True
        loop = asyncio.new_event_loop()
        # The loop's own reads and writes show whether the server is there: asyncua's health
        # probe (a read every second by default) would only share the channel with them.
        client = Client(self.url, timeout=max(self.timeout, 1.0), watchdog_intervall=WATCHDOG)
        try:
            loop.run_until_complete(
                asyncio.wait_for(self._connect(client), max(self.timeout, OPEN_TIMEOUT))
            )
        except BaseException as exc:
            self._teardown(loop, client, graceful=False)
            if isinstance(exc, PlantIOError):
                raise
            if not isinstance(exc, Exception):
                raise
            kind = "disconnected" if _kind(exc) == "timeout" else _kind(exc)
            raise PlantIOError(kind, f"{self.url}: {_describe(exc)}") from None
        self._loop, self._client = loop, client
        atexit.register(self.close)  # a process that ends without close() ends quietly

    async def _connect(self, client: Client) -> None:
        cfg = self.config
        if cfg.certificate is not None and cfg.private_key is not None:
            uri = _uri_of(cfg.certificate)
            if uri is not None:
                client.application_uri = uri
            await client.set_security(
                SecurityPolicyBasic256Sha256,
                cfg.certificate,
                cfg.private_key,
                mode=ua.MessageSecurityMode.SignAndEncrypt,
            )
        await client.connect()

    def close(self) -> None:
        """Close the session and the connection; idempotent. It waits at most ``timeout``
        for the last write's answer, then twice ``CLOSE_TIMEOUT`` for the server."""
        if self._pending and self._loop is not None:
            try:
                self.flush()
            except PlantIOError:
                pass  # closing anyway
        _forget(f for f, _ in self._pending)
        self._pending = []
        loop, client = self._loop, self._client
        self._loop = self._client = None
        atexit.unregister(self.close)
        if loop is not None:
            self._teardown(loop, client, graceful=True)

    @staticmethod
    def _teardown(
        loop: asyncio.AbstractEventLoop, client: Client | None, *, graceful: bool
    ) -> None:
        try:
            if client is not None and graceful:
                loop.run_until_complete(asyncio.wait_for(client.disconnect(), CLOSE_TIMEOUT))
        except Exception:
            pass  # the server is gone or slow: drop the socket below
        try:
            if client is not None:
                client.disconnect_socket()
            tasks = asyncio.all_tasks(loop)
            for t in tasks:
                t.cancel()
            if tasks:
                gathered = asyncio.gather(*tasks, return_exceptions=True)
                loop.run_until_complete(asyncio.wait_for(gathered, CLOSE_TIMEOUT))
        except Exception:
            pass
        finally:
            loop.close()

    # -- requests --------------------------------------------------------------------------
    def _protocol(self) -> Any:
        client = self._client
        protocol = None if client is None else client.uaclient.protocol
        if protocol is None:
            raise ConnectionError("connection is not open")
        return protocol

    @staticmethod
    def _results(protocol: Any, data: Any, response_type: Any) -> Any:
        protocol.check_answer(data, "")  # a ServiceFault raises its status
        response = struct_from_binary(response_type, data)
        response.ResponseHeader.ServiceResult.check()
        return response.Results

    async def _acknowledged(self, *, wait: bool) -> None:
        """Check the answers of the writes sent so far: those that have come, and (``wait``)
        the others, each until its own deadline; raise if one was refused, or is unanswered
        past its deadline. Writes are not held up by the answers of the ones before."""
        pending, self._pending = self._pending, []
        for i, (future, deadline) in enumerate(pending):
            if not (wait or future.done() or time.monotonic() >= deadline):
                self._pending = pending[i:]  # answers come in order: the rest are later
                return
            try:
                try:
                    data = await asyncio.wait_for(future, max(0.0, deadline - time.monotonic()))
                    codes = self._results(self._protocol(), data, ua.WriteResponse)
                except Exception as exc:
                    raise _fault(exc, "write (answered at a later request)", self.timeout) from None
                _check(codes[0], f"write {self.config.u_node}")
            except BaseException:  # a fault, a refused write, or the request's own timeout
                _forget(f for f, _ in pending[i + 1 :])
                raise

    async def _read(self, request: Any) -> Any:
        protocol = self._protocol()
        data = await protocol._send_request(request, self.timeout)
        # The server answers in order: every write sent before this read has its answer.
        await self._acknowledged(wait=False)
        return self._results(protocol, data, ua.ReadResponse)

    async def _send_write(self, request: Any) -> asyncio.Future[Any]:
        await self._acknowledged(wait=False)
        future: asyncio.Future[Any] = self._protocol()._send_request(request, self.timeout)
        return future

    def _run(self, coro: Any, what: str) -> Any:
        loop = self._loop
        if loop is None:
            coro.close()
            raise PlantIOError("disconnected", f"{what}: not connected to {self.url}")
        try:
            return loop.run_until_complete(asyncio.wait_for(coro, self.timeout))
        except PlantIOError:
            raise
        except Exception as exc:
            raise _fault(exc, what, self.timeout) from None

    def read(self, now: float) -> tuple[float, tuple[float, ...]]:
        """Output (and the state, with ``measures="state"``), read now; ``now`` is unused.

        The answers to the writes sent before it have come with it (the server answers in
        order); a refused one raises :class:`PlantIOError` here."""
        request = ua.ReadRequest()
        request.Parameters.NodesToRead = [
            ua.ReadValueId(NodeId=n, AttributeId=ua.AttributeIds.Value) for n in self._read_nodes
        ]
        values = self._run(self._read(request), "read")
        for node, dv in zip(self._read_nodes, values, strict=True):
            _check(dv.StatusCode, f"read {node.to_string()}")
        try:
            y = float(values[0].Value.Value)
            x = tuple(float(v) for v in values[1].Value.Value) if len(values) > 1 else ()
        except (TypeError, ValueError, AttributeError):
            raise PlantIOError("status", f"read: {self.config.y_node} holds no Double") from None
        return y, x

    def write(self, u: float, now: float) -> None:
        """Send ``u`` (a Double, the Value alone) to the action node and record ``(now, u)``.

        Returns once the request is on the wire: the action takes effect when the server
        handles it, and waiting for its answer would only delay the loop by the return
        trip, nor for the answers to earlier writes (a write at a packet's arrival may come
        just before a fast instant's). Answers are checked by the next requests (a read sees
        them all) or :meth:`close`,
        which raise :class:`PlantIOError` for a refused or unanswered write."""
        request = ua.WriteRequest()
        value = ua.DataValue(ua.Variant(float(u), ua.VariantType.Double))
        request.Parameters.NodesToWrite = [
            ua.WriteValue(NodeId=self._u, AttributeId=ua.AttributeIds.Value, Value=value)
        ]
        future = self._run(self._send_write(request), "write")
        self._pending.append((future, time.monotonic() + self.timeout))
        self.events.append((now, float(u)))

    def flush(self) -> None:
        """Wait for the answers to the writes sent; :class:`PlantIOError` if one was refused."""
        if self._pending:
            self._run(self._acknowledged(wait=True), "write")


def _forget(futures: Iterable[asyncio.Future[Any]]) -> None:
    """Let go of the answers of writes given up on (a fault came first): one that came is
    marked retrieved, one still awaited is cancelled. When the connection drops, asyncua sets
    its error on every request awaited; a future dropped with its error unread would have
    asyncio print "Future exception was never retrieved" and a traceback on stderr when it is
    collected, a fault already counted told again."""
    for f in futures:
        if f.done():
            if not f.cancelled():
                f.exception()
        else:
            f.cancel()


def _fault(exc: BaseException, what: str, timeout: float) -> PlantIOError:
    kind = _kind(exc)
    if kind == "timeout":
        return PlantIOError(kind, f"{what}: no answer in {timeout * 1e3:.3g} ms")
    return PlantIOError(kind, f"{what}: {_describe(exc)}")


def _describe(exc: BaseException) -> str:
    if isinstance(exc, ua.UaStatusCodeError):
        return ua.StatusCode(exc.code).name
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__

"""``[plant_io]``: how the local side reaches the plant (simulated, OPC UA, or a user's driver).

:class:`PlantIOConfig` is what a scenario's ``[plant_io]`` table says; the command line
(``dualrate local --plant-io``, ``--opcua-url``) overrides ``kind`` and ``url``. The node ids
default to the documented ones (docs/runtime.md).

>>> c = PlantIOConfig()
>>> c.kind, c.y_node, c.u_node, c.x_node, c.fail_safe
('sim', 'ns=2;s=dualrate.y', 'ns=2;s=dualrate.u', 'ns=2;s=dualrate.x', 'hold')
>>> PlantIOConfig(kind="opcua", url="opc.tcp://127.0.0.1:4840").url
'opc.tcp://127.0.0.1:4840'
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

PlantIOKind = Literal["sim", "opcua", "python"]
FailSafe = Literal["hold", "zero"]

Y_NODE = "ns=2;s=dualrate.y"
"""Default node of the position: Double, m."""
U_NODE = "ns=2;s=dualrate.u"
"""Default node of the action: Double, c.a.u."""
X_NODE = "ns=2;s=dualrate.x"
"""Default node of the state: array of Double; read only when the sensor measures the state."""


def node_ids(axis: str) -> tuple[str, str, str]:
    """The ``y``, ``u`` and ``x`` node ids of ``axis`` on a twin (``""``: the single axis,
    the defaults; ``a``: ``ns=2;s=dualrate.a.y``, ...), as ``local --opcua-axis`` takes them.

    >>> node_ids("")
    ('ns=2;s=dualrate.y', 'ns=2;s=dualrate.u', 'ns=2;s=dualrate.x')
    >>> node_ids("x")[:2]
    ('ns=2;s=dualrate.x.y', 'ns=2;s=dualrate.x.u')
    """
    prefix = "dualrate." if not axis else f"dualrate.{axis}."
    return tuple(f"ns=2;s={prefix}{n}" for n in ("y", "u", "x"))  # type: ignore[return-value]


@dataclass(frozen=True)
class PlantIOConfig:
    """How the local side reads and drives the plant.

    Attributes
    ----------
    kind : {"sim", "opcua", "python"}
        ``sim``: the scenario's plant integrated in real time inside the local (default);
        ``opcua``: an OPC UA server at ``url``; ``python``: a user's class ``target``.
    url : str or None
        ``opc.tcp://HOST:PORT`` of the OPC UA server.
    y_node, u_node, x_node : str
        OPC UA node ids of the position, the action and the state.
    target : str or None
        ``MODULE:CLASS`` of a user's :class:`~dualrate.runtime.plant_io.PlantIO` class.
    fail_safe : {"hold", "zero"}
        The action applied while the plant side fails: the last one written, or 0.
    timeout : float or None
        Seconds a read or write may take before it counts as a fault (default: from T).
    certificate, private_key : str or None
        PEM/DER files for OPC UA security (Basic256Sha256, SignAndEncrypt); without them
        the client connects with no security and says so.
    """

    kind: PlantIOKind = "sim"
    url: str | None = None
    y_node: str = Y_NODE
    u_node: str = U_NODE
    x_node: str = X_NODE
    target: str | None = None
    fail_safe: FailSafe = "hold"
    timeout: float | None = None
    certificate: str | None = None
    private_key: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("sim", "opcua", "python"):
            raise ValueError("kind: must be 'sim', 'opcua' or 'python'")
        if self.fail_safe not in ("hold", "zero"):
            raise ValueError("fail_safe: must be 'hold' or 'zero'")
        if self.timeout is not None and not self.timeout > 0:
            raise ValueError("timeout: must be positive")
        if (self.certificate is None) != (self.private_key is None):
            raise ValueError("certificate: give both certificate and private_key, or neither")

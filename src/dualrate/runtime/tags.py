"""The authentication tag of a datagram: HMAC-SHA256 truncated to :data:`TAG_SIZE` bytes.

The wire format (:mod:`dualrate.runtime.protocol`) ends every datagram with this tag, as
RFC 4868 truncates HMAC-SHA256 for IPsec; sixteen zero bytes when no key is used.
"""

from __future__ import annotations

from hashlib import sha256
from typing import Any

TAG_SIZE = 16
"""Bytes of the tag."""

_PADS: dict[bytes, tuple[Any, Any]] = {}
"""Per key, SHA-256 states after the HMAC's inner and outer padded keys (RFC 2104)."""


def tag(key: bytes, data: bytes) -> bytes:
    """HMAC-SHA256 of ``data`` truncated to :data:`TAG_SIZE` bytes.

    The hash states of the padded key are kept per key, so that each tag costs the two
    hashes of the message only (the value is ``hmac.digest(key, data, sha256)``'s).

    >>> import hmac
    >>> tag(bytes(32), b"x") == hmac.digest(bytes(32), b"x", sha256)[:TAG_SIZE]
    True
    """
    pads = _PADS.get(key)
    if pads is None:
        k = key if len(key) <= 64 else sha256(key).digest()
        k = k.ljust(64, b"\0")
        pads = sha256(bytes(b ^ 0x36 for b in k)), sha256(bytes(b ^ 0x5C for b in k))
        if len(_PADS) < 64:
            _PADS[key] = pads
    inner, outer = pads[0].copy(), pads[1].copy()
    inner.update(data)
    outer.update(inner.digest())
    return outer.digest()[:TAG_SIZE]

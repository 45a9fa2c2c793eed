"""The authentication tag of a message, on its CDR bytes (docs/ros.md, "Security", the exact layout).

An activeclass message ends with ``Signature signature`` (``string sender``, ``uint64 counter``,
``uint8[64] tag``), so its serialization (the 4-byte encapsulation header, then the CDR body)
ends with the 64 tag bytes, before the 0-3 padding bytes the header's last option bits count.
The **signed bytes** are :data:`DOMAIN`, the ROS type name (``activeclass_msgs/msg/PlannedAction``)
and a NUL, then the CDR body up to the tag: every field, the sender and the counter included,
and the type, so a tag is never valid on another kind of message.  The tag is Ed25519 (RFC 8032)
over them.  The sender serializes its message with a zero tag, signs, and puts the tag in place
(:func:`seal`); a receiver checks the bytes *as received* (:func:`tag_valid`): CDR leaves its
alignment padding undefined (Fast CDR writes whatever is in memory), so serializing the
received message again need not reproduce the sender's bytes.
"""

from __future__ import annotations

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

TAG_SIZE = 64
#: The CDR encapsulation header (representation id and options) before the body.
HEADER_SIZE = 4
#: Prefix of the signed bytes: the scheme and its version.
DOMAIN = b"activeclass-signature-v1\x00"


class TagError(ValueError):
    """Bytes too short to hold a tag: not an activeclass message with a signature field."""


def tag_span(data: bytes) -> tuple[int, int]:
    """``(start, end)`` of the tag in a serialized message."""
    if len(data) < HEADER_SIZE + TAG_SIZE:
        raise TagError(f"{len(data)} bytes cannot hold a CDR header and a {TAG_SIZE}-byte tag")
    end = len(data) - (data[3] & 0x03)  # the encapsulation options' padding count
    return end - TAG_SIZE, end


def signed_bytes(type_name: str, data: bytes) -> bytes:
    """What the tag of the serialized message ``data`` of type ``type_name`` covers."""
    start, _ = tag_span(data)
    return DOMAIN + type_name.encode() + b"\x00" + bytes(data[HEADER_SIZE:start])


def tag_of(data: bytes) -> bytes:
    start, end = tag_span(data)
    return bytes(data[start:end])


def seal(key: Ed25519PrivateKey, type_name: str, data: bytes) -> bytes:
    """``data`` (serialized with any tag) with its tag in place."""
    start, end = tag_span(data)
    return bytes(data[:start]) + key.sign(signed_bytes(type_name, data)) + bytes(data[end:])


def tag_valid(key: Ed25519PublicKey, type_name: str, data: bytes) -> bool:
    """Whether ``data``'s tag is ``key``'s signature of its signed bytes."""
    try:
        key.verify(tag_of(data), signed_bytes(type_name, data))
    except InvalidSignature:
        return False
    return True

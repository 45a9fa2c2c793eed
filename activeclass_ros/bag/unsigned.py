"""Messages recorded before signing, as this version's definitions read them.

Bags recorded before the ``signature`` field was added to the activeclass messages (such as
``bags/*.mcap``) decode by their own schemas everywhere; only the bag player needs their bytes in
the installed definition, to republish them.  Since ``Signature signature`` was appended as the
last field, the installed serialization of such a message is the recorded CDR body followed by an
unsigned signature, which :func:`with_empty_signature` appends: the empty ``sender`` string
(aligned to 4: length 1, a NUL), the ``uint64`` counter 0 (aligned to 8, XCDR1 as rmw_fastrtps
writes it) and the 64 zero bytes of the tag.  Such a message stays *unsigned*: receivers with a
keystore reject it, ``bag_player --keystore`` does not play it.
"""

from __future__ import annotations

from rosbags.typesys import get_types_from_msg

from .reader import BagChannel

#: The name of the field that the activeclass messages end with since signing.
SIGNATURE_FIELD = "signature"


def recorded_before_signing(channel: BagChannel) -> bool:
    """Whether ``channel``'s recorded definition lacks the signature field."""
    fields = get_types_from_msg(channel.definition, channel.type_name)[channel.type_name][1]
    return not any(name == SIGNATURE_FIELD for name, _ in fields)


def with_empty_signature(data: bytes) -> bytes:
    """A serialized message of a pre-signing definition, with an unsigned ``signature`` appended."""
    little = data[1] == 1  # CDR_LE (00 01); CDR_BE is 00 00
    body = bytearray(data[4:len(data) - (data[3] & 0x03)])
    body += bytes(-len(body) % 4) + (1).to_bytes(4, "little" if little else "big") + b"\x00"  # sender ""
    body += bytes(-len(body) % 8) + bytes(8)  # counter 0
    body += bytes(64)  # tag
    padding = -len(body) % 4
    return bytes(data[:2]) + bytes([0, padding]) + bytes(body) + bytes(padding)

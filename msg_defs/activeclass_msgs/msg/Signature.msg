# The authentication tag of the activeclass message that carries it as its last field
# (docs/ros.md, "Security"). Unsigned: sender empty, counter 0, tag all zeros.

# The signing identity (a key name of the keystore: "simulator", "classifier", ...).
string sender
# The sender's clock at signing (nanoseconds since the Unix epoch), strictly increasing per
# sender: receivers reject a counter not above the last one they accepted, or outside their
# time window.
uint64 counter
# Ed25519 signature (RFC 8032) of the signed bytes: the message's CDR serialization up to this
# field, after a domain prefix naming the type (docs/ros.md, "Security").
uint8[64] tag

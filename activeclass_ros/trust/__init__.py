"""Message authentication without ROS: keystores, Ed25519 tags over CDR bytes, replay windows.

In the spirit of MAVLink 2 message signing: every node has an identity (a key of the keystore,
:mod:`.keystore`); every activeclass message it publishes carries, in its last field
(``activeclass_msgs/Signature``), its identity, a per-sender counter (its clock in ns, strictly
increasing) and an Ed25519 tag over the message's CDR bytes (:mod:`.tags`); receivers accept a
message only from an identity allowed on its topic, with a valid tag and a counter above the
last one accepted and inside a time window (:mod:`.verifier`).  The layout and the exact bytes
covered are in ``docs/ros.md``, "Security".  The crypto is the ``cryptography`` package's
(OpenSSL); nothing here is crypto of its own.
"""

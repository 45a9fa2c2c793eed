"""activeclass_ros.trust without ROS: keystore files and modes, tags on bytes, the receiver's checks."""

from __future__ import annotations

import os
import stat

import pytest
from cryptography.hazmat.primitives import serialization

from activeclass_ros.trust.keystore import (STANDARD_IDENTITIES, KeystoreError, add_identity, init_keystore,
                                            load_private_key, load_public_keys)
from activeclass_ros.trust.tags import DOMAIN, TAG_SIZE, seal, signed_bytes, tag_of, tag_valid
from activeclass_ros.trust.verifier import Reason, RejectionLog, Signer, Verifier

TYPE = "activeclass_msgs/msg/PlannedAction"
ALLOWED = {TYPE: ("classifier*",), "activeclass_msgs/msg/TargetObservation": ("simulator*", "sensor*")}


def cdr(body: bytes, padding: int = 0) -> bytes:
    """Bytes laid out as a serialized message: CDR_LE header (padding count in the options), the body,
    a zero tag, the padding."""
    return bytes([0, 1, 0, padding]) + body + bytes(TAG_SIZE) + bytes(padding)


@pytest.fixture(scope="module")
def keystore(tmp_path_factory):
    directory = tmp_path_factory.mktemp("keys") / "store"
    init_keystore(directory)
    return directory


def test_init_makes_the_standard_identities_with_private_keys_0600(keystore):
    assert stat.S_IMODE(os.stat(keystore).st_mode) == 0o700
    for name in STANDARD_IDENTITIES:
        assert stat.S_IMODE(os.stat(keystore / f"{name}.key").st_mode) == 0o600
        assert stat.S_IMODE(os.stat(keystore / f"{name}.pub").st_mode) == 0o644
        public = load_public_keys(keystore)[name]
        private = load_private_key(keystore, name)
        raw = serialization.Encoding.Raw, serialization.PublicFormat.Raw
        assert private.public_key().public_bytes(*raw) == public.public_bytes(*raw)
    assert sorted(load_public_keys(keystore)) == sorted(STANDARD_IDENTITIES)
    assert sorted(p.name for p in keystore.iterdir()) == sorted(f"{n}.{s}" for n in STANDARD_IDENTITIES
                                                                for s in ("key", "pub"))  # no temporaries left


def test_keys_are_never_overwritten(keystore, tmp_path):
    before = (keystore / "simulator.key").read_bytes()
    with pytest.raises(KeystoreError, match="never overwritten"):
        init_keystore(keystore)
    with pytest.raises(KeystoreError, match="never overwritten"):
        add_identity(keystore, "simulator")
    assert (keystore / "simulator.key").read_bytes() == before
    add_identity(tmp_path / "other", "sensor_uav2")
    assert sorted(p.name for p in (tmp_path / "other").iterdir()) == ["sensor_uav2.key", "sensor_uav2.pub"]
    with pytest.raises(KeystoreError, match="letters, digits"):
        add_identity(tmp_path / "other", "../escape")


def test_a_group_or_world_readable_private_key_is_refused(tmp_path):
    add_identity(tmp_path, "classifier")
    for mode in (0o640, 0o604, 0o644):
        os.chmod(tmp_path / "classifier.key", mode)
        with pytest.raises(KeystoreError, match=f"readable by group or others \\(mode {mode:04o}\\)"):
            load_private_key(tmp_path, "classifier")
    os.chmod(tmp_path / "classifier.key", 0o600)
    load_private_key(tmp_path, "classifier")
    with pytest.raises(KeystoreError, match="no key of identity 'simulator'"):
        load_private_key(tmp_path, "simulator")
    with pytest.raises(KeystoreError, match="no such directory"):
        load_public_keys(tmp_path / "missing")


def test_tag_is_ed25519_over_domain_type_and_body(keystore):
    key = load_private_key(keystore, "classifier")
    for padding in (0, 2):
        data = cdr(b"\x05\x00\x00\x00body" + b"\x07" * 8, padding)
        sealed = seal(key, TYPE, data)
        assert len(sealed) == len(data) and sealed[:-TAG_SIZE - padding] == data[:-TAG_SIZE - padding]
        assert sealed[len(sealed) - padding:] == data[len(data) - padding:]
        expected = DOMAIN + TYPE.encode() + b"\x00" + data[4:len(data) - TAG_SIZE - padding]
        assert signed_bytes(TYPE, sealed) == expected
        # an independent check: the public key verifies the tag over exactly those bytes
        key.public_key().verify(tag_of(sealed), expected)
        assert tag_valid(key.public_key(), TYPE, sealed)
        assert not tag_valid(key.public_key(), "activeclass_msgs/msg/Belief", sealed)  # bound to the type
        tampered = bytearray(sealed)
        tampered[9] ^= 1
        assert not tag_valid(key.public_key(), TYPE, bytes(tampered))


def verifier_and_clock(keystore, window=30.0):
    now = [10**18]
    return Verifier(load_public_keys(keystore), ALLOWED, window, clock=lambda: now[0]), now


def signed(keystore, name, counter, body=b"\x01\x02\x03\x04", type_name=TYPE):
    return seal(load_private_key(keystore, name), type_name, cdr(body + counter.to_bytes(8, "little")))


def test_verifier_accepts_an_allowed_fresh_authentic_message_only(keystore, tmp_path):
    verifier, now = verifier_and_clock(keystore)
    t = now[0]
    assert verifier.check(TYPE, signed(keystore, "classifier", t), "classifier", t) is None
    assert verifier.check(TYPE, signed(keystore, "classifier", t), "classifier", t) is Reason.REPLAYED
    assert verifier.check(TYPE, signed(keystore, "classifier", t - 1), "classifier", t - 1) is Reason.REPLAYED
    assert verifier.check(TYPE, signed(keystore, "classifier", t + 1), "classifier", t + 1) is None
    assert verifier.check(TYPE, cdr(b"\x00" * 12), "", 0) is Reason.UNSIGNED
    add_identity(tmp_path, "stranger")
    stranger = seal(load_private_key(tmp_path, "stranger"), TYPE, cdr(b"\x00" * 12))
    assert verifier.check(TYPE, stranger, "stranger", t + 2) is Reason.UNKNOWN_SENDER
    # a simulator's genuine key, but a classifier's message: not allowed on the topic
    assert verifier.check(TYPE, signed(keystore, "simulator", t + 2), "simulator", t + 2) is Reason.NOT_ALLOWED
    # signed with the simulator's key, claiming to be the classifier: another identity's key
    assert verifier.check(TYPE, signed(keystore, "simulator", t + 2), "classifier", t + 2) is Reason.BAD_TAG
    old = t - 31 * 10**9
    assert verifier.check(TYPE, signed(keystore, "classifier", old), "classifier", old) is Reason.OUTSIDE_WINDOW
    ahead = t + 31 * 10**9
    assert verifier.check(TYPE, signed(keystore, "classifier", ahead), "classifier", ahead) is Reason.OUTSIDE_WINDOW
    assert verifier.accepted == 2
    assert verifier.rejected == {Reason.REPLAYED: 2, Reason.UNSIGNED: 1, Reason.UNKNOWN_SENDER: 1,
                                 Reason.NOT_ALLOWED: 1, Reason.BAD_TAG: 1, Reason.OUTSIDE_WINDOW: 2}
    sensor_type = "activeclass_msgs/msg/TargetObservation"
    assert verifier.check(sensor_type, signed(keystore, "sensor", t, type_name=sensor_type), "sensor", t) is None


def test_counters_are_per_sender_and_type_and_a_recording_has_no_window(keystore):
    verifier = Verifier(load_public_keys(keystore), ALLOWED, window=None)
    obs = "activeclass_msgs/msg/TargetObservation"
    assert verifier.check(obs, signed(keystore, "simulator", 5, type_name=obs), "simulator", 5) is None
    assert verifier.check(obs, signed(keystore, "sensor", 3, type_name=obs), "sensor", 3) is None
    assert verifier.check(TYPE, signed(keystore, "classifier", 1), "classifier", 1) is None
    assert verifier.check(obs, signed(keystore, "simulator", 5, type_name=obs), "simulator", 5) is Reason.REPLAYED


def test_signer_counters_strictly_increase_on_a_stuck_clock(keystore):
    signer = Signer("classifier", load_private_key(keystore, "classifier"), clock=lambda: 1000)
    assert [signer.next_counter() for _ in range(3)] == [1000, 1001, 1002]


def test_rejection_log_says_each_kind_once_then_at_most_every_period():
    now = [0.0]
    log = RejectionLog(period=10.0, clock=lambda: now[0])
    first = log.note("/activeclass/action", Reason.UNSIGNED, "")
    assert "a sender without keys" in first and "unsigned" in first
    assert [log.note("/activeclass/action", Reason.UNSIGNED, "") for _ in range(50)] == [None] * 50
    assert "bad tag" in log.note("/activeclass/action", Reason.BAD_TAG, "classifier")  # a new kind: at once
    now[0] = 10.5
    assert log.note("/activeclass/action", Reason.UNSIGNED, "").startswith("rejected 51 more message(s)")
    assert log.note("/activeclass/action", Reason.UNSIGNED, "") is None

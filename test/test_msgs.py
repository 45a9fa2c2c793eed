"""Tests of the activeclass_msgs ROS 2 interfaces (msg_defs/activeclass_msgs).

Needs the interfaces built into the venv: ``scripts/build_msgs.sh``. The
tests are skipped (with that hint) where rclpy or activeclass_msgs cannot be
imported.
"""

import json
import math
import os
import random
import subprocess
import sys
import textwrap

import pytest

import rclpy  # noqa: E402 - pinned ROS 2 wheels and the package `make` builds: fail, never skip
from activeclass_msgs import msg, srv  # noqa: E402

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

HEADER = {"header": "std_msgs/Header"}

EXPECTED_FIELDS = {
    "TypeDetection": {
        **HEADER,
        "animal_id": "string",
        "observed_type": "string",
        "distance": "double",
        "line_of_sight": "boolean",
        "position": "geometry_msgs/Point",
    },
    "TargetObservation": {
        **HEADER,
        "target_id": "string",
        "scenario": "string",
        "run_id": "string",
        "episode": "uint32",
        "step": "uint32",
        "state": "string",
        "row": "int32",
        "col": "int32",
        "position": "geometry_msgs/Point",
        "sensor_position": "geometry_msgs/Point",
        "observation": "string",
        "detections": "sequence<activeclass_msgs/TypeDetection>",
        "last_action": "string",
        "terminal": "boolean",
    },
    "Belief": {
        **HEADER,
        "target_id": "string",
        "episode": "uint32",
        "step": "uint32",
        "model_names": "sequence<string>",
        "probabilities": "sequence<double>",
        "attribute": "string",
        "values": "sequence<string>",
        "marginals": "sequence<double>",
        "thresholds": "sequence<double>",
        "accumulated_cost": "double",
        "cost_bound": "double",
        "horizon": "uint32",
        "status": "string",
        "status_detail": "string",
    },
    "PlannedAction": {
        **HEADER,
        "target_id": "string",
        "run_id": "string",
        "episode": "uint32",
        "step": "uint32",
        "action": "string",
        "planner": "string",
        "value_estimate": "double",
        "simulations": "uint32",
        "planning_time": "double",
    },
    "ClassificationDecision": {
        **HEADER,
        "target_id": "string",
        "run_id": "string",
        "episode": "uint32",
        "attribute": "string",
        "value": "string",
        "confidence": "double",
        "steps": "uint32",
        "cost": "double",
        "outcome": "uint8",
        "outcome_name": "string",
        "detail": "string",
    },
    "GroundTruth": {
        **HEADER,
        "target_id": "string",
        "episode": "uint32",
        "model_name": "string",
        "attribute_names": "sequence<string>",
        "attribute_values": "sequence<string>",
    },
}


@pytest.mark.parametrize("name", sorted(EXPECTED_FIELDS))
def test_message_fields(name):
    cls = getattr(msg, name)
    fields = cls.get_fields_and_field_types()
    # Order matters for the wire format; header comes first everywhere.
    assert list(fields.items()) == list(EXPECTED_FIELDS[name].items())
    cls()  # default-constructible


def test_service_fields():
    req = srv.ResetEpisode.Request.get_fields_and_field_types()
    resp = srv.ResetEpisode.Response.get_fields_and_field_types()
    assert req == {"seed": "int64", "true_model": "string", "episode": "uint32"}
    assert resp == {"success": "boolean", "message": "string", "episode": "uint32"}
    r = srv.ResetEpisode.Request(seed=-1)
    assert r.seed == -1 and r.true_model == "" and r.episode == 0


def test_constants():
    assert msg.Belief.STATUS_OK == "ok"
    assert msg.Belief.STATUS_REJECTED == "rejected"
    assert msg.Belief.STATUS_TERMINAL == "terminal"
    d = msg.ClassificationDecision
    assert (d.CLASSIFIED, d.UNSAFE, d.COST_EXHAUSTED, d.HORIZON_REACHED, d.ABORTED) == (0, 1, 2, 3, 4)
    assert set(d.get_fields_and_field_types()) >= {"outcome", "outcome_name"}


def test_field_type_checks():
    # Since kilted, setters only check types with check_fields=True or
    # ROS_PYTHON_CHECK_FIELDS=1 in the environment.
    o = msg.TargetObservation(check_fields=True)
    with pytest.raises(AssertionError):
        o.episode = -1  # uint32
    with pytest.raises(AssertionError):
        o.row = "3"
    with pytest.raises(AssertionError):
        msg.ClassificationDecision(check_fields=True).outcome = 256  # uint8
    o.row = -1
    o.col = -1
    assert (o.row, o.col) == (-1, -1)


def _observation():
    from geometry_msgs.msg import Point

    o = msg.TargetObservation(
        target_id="t7", scenario="grid_3x3", episode=2, step=5, state="s_1_2",
        row=1, col=2, position=Point(x=1.0, y=2.0, z=0.0),
        sensor_position=Point(x=0.5, y=-1.5, z=10.0), observation="z_seen",
        last_action="move_north", terminal=False)
    o.header.frame_id = "map"
    o.header.stamp.sec = 12
    o.header.stamp.nanosec = 345
    o.detections = [
        msg.TypeDetection(animal_id="a1", observed_type="deer", distance=3.25,
                          line_of_sight=True, position=Point(x=1.0, y=2.0)),
        msg.TypeDetection(animal_id="a2", observed_type="", distance=math.inf,
                          line_of_sight=False),
    ]
    return o


def test_cdr_round_trip_all_types():
    samples = [
        _observation(),
        msg.Belief(target_id="t", model_names=["m0", "m1"], probabilities=[0.25, 0.75],
                   attribute="type", values=["deer", "boar"], marginals=[0.4, 0.6],
                   thresholds=[0.9, 0.9], accumulated_cost=1.5, cost_bound=10.0,
                   horizon=20, status=msg.Belief.STATUS_REJECTED, status_detail="obs"),
        msg.PlannedAction(target_id="t", episode=1, step=2, action="look", planner="pomcp",
                          value_estimate=-0.5, simulations=1000, planning_time=0.01),
        msg.ClassificationDecision(target_id="t", attribute="type", value="deer",
                                   confidence=0.95, steps=9, cost=4.0,
                                   outcome=msg.ClassificationDecision.CLASSIFIED,
                                   outcome_name="CLASSIFIED"),
        msg.GroundTruth(target_id="t", model_name="m1", attribute_names=["type"],
                        attribute_values=["boar"]),
        srv.ResetEpisode.Request(seed=-1, true_model="m0", episode=4),
        srv.ResetEpisode.Response(success=True, message="ok", episode=4),
    ]
    for m in samples:
        data = serialize_message(m)
        assert isinstance(data, bytes) and len(data) > 4
        back = deserialize_message(data, type(m))
        assert back == m, type(m).__name__
    back = deserialize_message(serialize_message(samples[0]), msg.TargetObservation)
    assert back.detections[1].distance == math.inf
    assert back.detections[0].observed_type == "deer"
    assert back.header.stamp.nanosec == 345


# ----------------------------------------------------------- two processes
_SUBSCRIBER = textwrap.dedent("""
    import json, sys
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
    from activeclass_msgs.msg import TargetObservation

    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    with rclpy.init():
        node = rclpy.create_node("test_sub")
        got = []
        node.create_subscription(TargetObservation, "observation", got.append, qos)
        print("READY", flush=True)
        end = node.get_clock().now().nanoseconds + 20 * 10**9
        while not got and node.get_clock().now().nanoseconds < end:
            rclpy.spin_once(node, timeout_sec=0.1)
        if not got:
            sys.exit("no message received")
        m = got[0]
        print(json.dumps({
            "target_id": m.target_id, "step": m.step, "row": m.row,
            "frame_id": m.header.frame_id, "sensor_z": m.sensor_position.z,
            "detections": [[d.animal_id, d.observed_type, d.distance, d.line_of_sight]
                           for d in m.detections],
        }), flush=True)
""")

_PUBLISHER = textwrap.dedent("""
    import sys, time
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
    from geometry_msgs.msg import Point
    from activeclass_msgs.msg import TargetObservation, TypeDetection

    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    with rclpy.init():
        node = rclpy.create_node("test_pub")
        pub = node.create_publisher(TargetObservation, "observation", qos)
        m = TargetObservation(target_id="t1", step=3, row=-1, col=-1,
                              sensor_position=Point(z=12.5))
        m.header.frame_id = "map"
        m.detections = [TypeDetection(animal_id="a1", observed_type="deer",
                                      distance=2.5, line_of_sight=True),
                        TypeDetection(animal_id="a2", observed_type="boar",
                                      distance=7.0, line_of_sight=False)]
        deadline = time.monotonic() + 20
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        if pub.get_subscription_count() == 0:
            sys.exit("no subscriber matched")
        # Keep publishing until stdin closes (the test is done) or timeout.
        pub.publish(m)
        import select
        while time.monotonic() < deadline:
            if select.select([sys.stdin], [], [], 0.2)[0]:
                break
            pub.publish(m)
""")


def _ros_env():
    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(random.randint(1, 100)),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        FASTDDS_BUILTIN_TRANSPORTS="UDPv4",
    )
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.pop("ROS_STATIC_PEERS", None)
    return env


def test_pub_sub_between_processes():
    env = _ros_env()
    sub = subprocess.Popen([sys.executable, "-c", _SUBSCRIBER], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pub = subprocess.Popen([sys.executable, "-c", _PUBLISHER], env=env,
                           stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        out, err = sub.communicate(timeout=40)
    except subprocess.TimeoutExpired:
        sub.kill()
        out, err = sub.communicate()
    finally:
        pub.stdin.close()  # tells the publisher to stop
        try:
            pub.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pub.kill()
            pub.wait()
    assert sub.returncode == 0, f"subscriber failed:\n{out}\n{err}\npublisher:\n{pub.stderr.read()}"
    lines = out.strip().splitlines()
    assert lines[0] == "READY"
    got = json.loads(lines[-1])
    assert got == {
        "target_id": "t1", "step": 3, "row": -1, "frame_id": "map", "sensor_z": 12.5,
        "detections": [["a1", "deer", 2.5, True], ["a2", "boar", 7.0, False]],
    }


def test_service_call_in_process(monkeypatch):
    from rclpy.executors import SingleThreadedExecutor

    for k, v in _ros_env().items():
        if k.startswith(("ROS_", "FASTDDS_")):
            monkeypatch.setenv(k, v)
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    with rclpy.init():
        node = rclpy.create_node("test_reset_episode")
        calls = []

        def handle(req, resp):
            calls.append((req.seed, req.true_model, req.episode))
            resp.success = True
            resp.message = "reset"
            resp.episode = req.episode
            return resp

        node.create_service(srv.ResetEpisode, "reset_episode", handle)
        cli = node.create_client(srv.ResetEpisode, "reset_episode")
        assert cli.wait_for_service(timeout_sec=10.0)
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        fut = cli.call_async(srv.ResetEpisode.Request(seed=-1, true_model="", episode=7))
        ex.spin_until_future_complete(fut, timeout_sec=10.0)
        res = fut.result()
        assert res is not None and res.success and res.episode == 7
        assert calls == [(-1, "", 7)]
        ex.shutdown()
        node.destroy_node()

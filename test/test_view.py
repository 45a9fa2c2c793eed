"""Bag -> rerun conversion, read back with ``rerun.chunk.RrdReader``: values, timelines, decision
rows, threshold lines, the blueprint; the classifier's live recording equals ``view`` of its bag;
a headless screenshot.

The screenshot test needs a Vulkan driver (Debian's mesa-vulkan-drivers, installed by
scripts/system_deps.sh) and skips with that reason where it is missing.
"""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
import uuid
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from activeclass_ros.bag import BagError, BagWriter, read_bag
from activeclass_ros.online.interface import ACTION_TYPE, BELIEF_TYPE, DECISION_TYPE, GROUND_TRUTH_TYPE, OBSERVATION_TYPE
from activeclass_ros.cli import main
from activeclass_ros.viz.convert import bag_to_rrd
from activeclass_ros.viz.scene import HIDING_COLOUR, OBSTACLE_COLOUR, SENSITIVE_COLOUR
from activeclass_ros.viz.screenshot import screenshot_rrd, vulkan_available
from activeclass_ros.viz.viewer import ViewerUnavailable, viewer_executable

from bag_helpers import BAGS, TIMELINES, copy_bag, read_rrd


def timelines_of(path: Path) -> dict[str, set[str]]:
    """``entity -> timelines`` of every temporal chunk of the recording."""
    out: dict[str, set[str]] = defaultdict(set)
    for chunk in RrdReader(path).stream().to_chunks():
        if not chunk.is_static and not chunk.entity_path.startswith("/__"):
            out[chunk.entity_path] |= set(chunk.timeline_names)
    return dict(out)


def blueprint_of(path: Path) -> dict:
    """The last blueprint of the file as a tree of containers and views (ids replaced by their
    place in the tree, absolute times by ``"<time>"``): two recordings with the same layout give
    equal trees."""
    parts: dict[str, dict[str, object]] = defaultdict(dict)
    for chunk in last_blueprint(path):
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:
                values = [v for v in batch.column(name).to_pylist() if v is not None]
                if values:
                    parts[chunk.entity_path.strip("/")][name] = values[-1]

    def timeless(name: str, value):
        return "<time>" if name in ("TimeAxis:view_range", "TimePanelBlueprint:time_selection") else value

    def node(path: str) -> dict:
        own = {k: v for k, v in parts[path].items() if k not in ("ContainerBlueprint:contents",
                                                                 "ContainerBlueprint:active_tab")}
        contents = parts[path].get("ContainerBlueprint:contents", [])
        tree = {"self": own, "children": [node(c) for c in contents]}
        if "ContainerBlueprint:active_tab" in parts[path]:
            tree["active_tab"] = contents.index(parts[path]["ContainerBlueprint:active_tab"][0])
        for sub, values in parts.items():
            if sub.startswith(path + "/"):
                tree[sub[len(path) + 1:]] = {k: timeless(k, v) for k, v in values.items()}
        return tree

    root = parts["viewport"]["ViewportBlueprint:root_container"]
    return {"root": node(f"container/{uuid.UUID(bytes=bytes(root[0]))}"),
            "time_panel": {k: timeless(k, v) for k, v in parts["time_panel"].items()}}


def last_blueprint(path: Path) -> list:
    """The chunks of the blueprint sent last (a live logger sends several; the viewer shows the
    newest): the blueprint store with the latest ``log_time``."""
    reader = RrdReader(path)
    stores = [list(reader.stream(store=store).to_chunks()) for store in reader.blueprints()]

    def sent(chunks: list) -> int:
        return max(max(c.to_record_batch().column("log_time").cast("int64").to_pylist()) for c in chunks)

    return max(stores, key=sent)


def decoded(bag, type_name: str) -> list:
    return [bag.decode(m) for m in bag.messages(type_name)]


@pytest.fixture(scope="module")
def intruder_rrd(tmp_path_factory):
    path = tmp_path_factory.mktemp("view") / "intruder.rrd"
    bag_to_rrd(read_bag(BAGS / "intruder.mcap"), path)
    return path


def test_rrd_has_the_logged_values(intruder_rrd):
    bag = read_bag(BAGS / "intruder.mcap")
    rrd = read_rrd(intruder_rrd)
    beliefs = decoded(bag, BELIEF_TYPE)
    observations = decoded(bag, OBSERVATION_TYPE)
    for j, value in enumerate(beliefs[0].values):
        logged = [v[0] for v in rrd[f"/targets/t0/belief/{value}"]["Scalars:scalars"]]
        assert sum(np.isnan(logged)) == sum(o.step == 0 for o in observations)  # one gap before each episode
        assert [v for v in logged if not np.isnan(v)] == pytest.approx([b.marginals[j] for b in beliefs])
    positions = np.array([p[0] for p in rrd["/targets/t0/map/target"]["Points2D:positions"]])
    assert positions == pytest.approx(np.array([[o.position.x, o.position.y] for o in observations]))
    trails = rrd["/targets/t0/map/trail"]["LineStrips2D:strips"]
    assert [len(t[0]) for t in trails] == [o.step + 1 for o in observations]
    texts = rrd["/targets/t0/log"]["TextLog:text"]
    n_text = sum(len(decoded(bag, t)) for t in (ACTION_TYPE, DECISION_TYPE, GROUND_TRUTH_TYPE))
    assert len(texts) == n_text + sum(o.step == 0 for o in observations)
    grid = np.array(rrd["static:/map/grid"]["Image:buffer"][0], dtype=np.uint8)
    assert grid.size == 8 * 8 * 3
    assert [len(bars) for bars in rrd["/targets/t0/bars"]["Boxes2D:half_sizes"]] == [len(b.values) for b in beliefs]
    labels = rrd["/targets/t0/bars/labels"]["Points2D:labels"]
    assert labels[-1] == [f"{v}\n{m:.2f}" for v, m in zip(beliefs[-1].values, beliefs[-1].marginals)]


def test_every_row_has_episode_and_step_timelines(intruder_rrd):
    bag = read_bag(BAGS / "intruder.mcap")
    assert all(timelines == TIMELINES for timelines in timelines_of(intruder_rrd).values())
    rrd = read_rrd(intruder_rrd)
    beliefs = decoded(bag, BELIEF_TYPE)
    value = beliefs[0].values[0]
    rows = rrd[f"/targets/t0/belief/{value}"]
    real = [k for k, v in enumerate(rows["Scalars:scalars"]) if not np.isnan(v[0])]
    assert [(rows["episode"][k], rows["step"][k]) for k in real] == [(b.episode, b.step) for b in beliefs]
    actions = decoded(bag, ACTION_TYPE)
    log = rrd["/targets/t0/log"]
    acted = [(e, s) for e, s, t in zip(log["episode"], log["step"], log["TextLog:text"]) if "(exact: P(classified in time)" in t[0]]
    assert acted == [(a.episode, a.step) for a in actions]


def test_one_decision_row_per_decision_on_the_belief_plot(intruder_rrd):
    bag = read_bag(BAGS / "intruder.mcap")
    decisions = decoded(bag, DECISION_TYPE)
    rrd = read_rrd(intruder_rrd)
    rows = {e: c for e, c in rrd.items() if e.startswith("/targets/t0/belief/decisions/")}
    assert sum(len(c["Scalars:scalars"]) for c in rows.values()) == len(decisions)
    truths = {g.episode: g.model_name for g in decoded(bag, GROUND_TRUTH_TYPE)}  # intruder: model = class
    for d in decisions:
        judged = ("_right" if d.value == truths[d.episode] else "_wrong") if d.value else ""
        entity = f"/targets/t0/belief/decisions/{d.outcome_name}" + (f"_{d.value}" if d.value else "") + judged
        column = rows[entity]
        k = column["episode"].index(d.episode)
        assert column["step"][k] == d.steps
        assert column["Scalars:scalars"][k][0] == pytest.approx(d.confidence)
        name = rrd[f"static:{entity}"]["SeriesPoints:names"][0][0]
        assert d.outcome_name in name and (d.value == "" or f"class={d.value}" in name)


def test_one_labelled_threshold_line_per_distinct_lambda(tmp_path, intruder_rrd):
    rrd = read_rrd(intruder_rrd)
    lines = sorted(e for e in rrd if e.startswith("/targets/t0/belief/lambda_"))
    assert lines == ["/targets/t0/belief/lambda_0.9"]  # human and animal share lambda = 0.9
    assert rrd["static:/targets/t0/belief/lambda_0.9"]["SeriesLines:names"][0] == ["lambda = 0.9 (human, animal)"]
    bag_to_rrd(read_bag(BAGS / "medical.mcap"), tmp_path / "medical.rrd")
    medical = read_rrd(tmp_path / "medical.rrd")
    names = {e: medical[f"static:{e}"]["SeriesLines:names"][0][0] for e in medical
             if e.startswith("/targets/t0/belief/lambda_")}
    thresholds = decoded(read_bag(BAGS / "medical.mcap"), BELIEF_TYPE)[0].thresholds
    assert len(names) == len(set(thresholds)) == 2
    assert names == {"/targets/t0/belief/lambda_0.8": "lambda = 0.8 (1)", "/targets/t0/belief/lambda_0.7": "lambda = 0.7 (2)"}


def test_medical_has_stage_and_treatment_states(tmp_path):
    bag = read_bag(BAGS / "medical.mcap")
    bag_to_rrd(bag, tmp_path / "medical.rrd")
    rrd = read_rrd(tmp_path / "medical.rrd")
    assert not any(entity.startswith(("/map", "/targets/t0/map")) for entity in rrd)
    assert [v[0] for v in rrd["/targets/t0/stage"]["StateChange:state"]] == [o.state for o in decoded(bag, OBSERVATION_TYPE)]
    assert [v[0] for v in rrd["/targets/t0/treatment"]["StateChange:state"]] == [a.action for a in decoded(bag, ACTION_TYPE)]
    views = {v["self"]["ViewBlueprint:class_identifier"][0]: v for v in _views(blueprint_of(tmp_path / "medical.rrd"))}
    assert "StateTimeline" in views and "2D" in views  # states beside the bars, no map


def test_wildlife_draws_uav_and_animals(tmp_path):
    bag = read_bag(BAGS / "wildlife.mcap")
    bag_to_rrd(bag, tmp_path / "wildlife.rrd")
    rrd = read_rrd(tmp_path / "wildlife.rrd")
    observations = decoded(bag, OBSERVATION_TYPE)
    crosses = rrd["/targets/t0/map/uav"]["LineStrips2D:strips"]
    centres = np.array([np.mean(np.array(c[0]), axis=0) for c in crosses])  # the cross is centred on the UAV
    assert centres == pytest.approx(np.array([[o.sensor_position.x, o.sensor_position.y] for o in observations]))
    animals = rrd["/targets/t0/map/animals"]
    assert [len(a) for a in animals["Points2D:positions"]] == [len(o.detections) for o in observations]
    assert animals["Points2D:labels"][0] == [d.animal_id for d in observations[0].detections]
    title = _views(blueprint_of(tmp_path / "wildlife.rrd"))[0]["self"]["ViewBlueprint:display_name"][0]
    assert "UAV" in title and "green" not in title and "yellow" not in title


def _views(tree: dict) -> list[dict]:
    """The views of a :func:`blueprint_of` tree, depth first."""
    if "ViewBlueprint:class_identifier" in tree.get("self", {}):
        return [tree]
    return [v for child in tree.get("children", tree.get("root", {}).get("children", [])) for v in _views(child)]


def test_blueprint_opens_on_the_last_or_the_chosen_episode(tmp_path, intruder_rrd):
    bag = read_bag(BAGS / "intruder.mcap")
    last = max(d.episode for d in decoded(bag, DECISION_TYPE))
    plots = [v for v in _views(blueprint_of(intruder_rrd)) if v["self"]["ViewBlueprint:class_identifier"] == ["TimeSeries"]]
    names = [p["self"]["ViewBlueprint:display_name"][0] for p in plots]
    assert names[0].startswith(f"t0, episode {last}:") and names[1].startswith("t0, all episodes")
    assert "TimeAxis" in plots[0] and "TimeAxis" not in plots[1]  # the first zoomed, the second the whole run
    assert main(["view", str(BAGS / "intruder.mcap"), "--rrd", str(tmp_path / "e2.rrd"), "--episode", "2"]) == 0
    chosen = _views(blueprint_of(tmp_path / "e2.rrd"))
    assert any(v["self"]["ViewBlueprint:display_name"][0].startswith("t0, episode 2:") for v in chosen)
    spans = {}
    for e, t in zip(*(read_rrd(tmp_path / "e2.rrd")["/targets/t0/map/target"][k] for k in ("episode", "time"))):
        spans.setdefault(e, []).append(t)
    selection = _time_selection(tmp_path / "e2.rrd")
    assert selection["min"] <= min(spans[2]) and max(spans[2]) <= selection["max"] < min(spans[3])


def _time_selection(path: Path) -> dict:
    for chunk in last_blueprint(path):
        batch = chunk.to_record_batch()
        if "TimePanelBlueprint:time_selection" in batch.schema.names:
            return batch.column("TimePanelBlueprint:time_selection").to_pylist()[-1][0]
    raise AssertionError("no time selection in the blueprint")


def test_view_of_an_episode_not_in_the_bag_is_one_clear_error(tmp_path, capsys):
    assert main(["view", str(BAGS / "intruder.mcap"), "--rrd", str(tmp_path / "x.rrd"), "--episode", "99"]) == 2
    assert "episode 99 is not in the run (episodes 0..5)" in capsys.readouterr().err
    assert not (tmp_path / "x.rrd").exists()  # nothing left behind


def two_target_bag(source: Path, target: Path) -> Path:
    """``source`` with every message repeated for a second target ``t1``."""
    bag = read_bag(source)
    with BagWriter(target, metadata=bag.metadata) as writer:
        ids = {c.id: writer.add_topic(c.topic, c.type_name, definition=c.definition, channel_metadata=c.metadata)
               for c in bag.channels.values()}
        for m in bag.messages():
            writer.write(ids[m.channel.id], m.data, m.log_time, m.publish_time)
            copy = dataclasses.replace(bag.decode(m), target_id="t1")
            writer.write(ids[m.channel.id], bag.encode(copy, m.channel.type_name), m.log_time + 1, m.publish_time + 1)
    return target


def test_each_target_has_its_subtree_and_its_tab(tmp_path):
    path = two_target_bag(BAGS / "intruder.mcap", tmp_path / "two.mcap")
    result = bag_to_rrd(read_bag(path), tmp_path / "two.rrd")
    assert result.targets == 2
    rrd = read_rrd(tmp_path / "two.rrd")
    subtrees = {e.split("/")[2] for e in rrd if e.startswith("/targets/")}
    assert subtrees == {"t0", "t1"}
    for entity in [e for e in rrd if e.startswith("/targets/t0/")]:
        twin = entity.replace("/t0/", "/t1/", 1)
        assert len(rrd[twin].get("time", [])) == len(rrd[entity].get("time", [])), entity
    tree = blueprint_of(tmp_path / "two.rrd")
    origins = {v["self"]["ViewBlueprint:space_origin"][0] for v in _views(tree)}
    assert {"/targets/t0/belief", "/targets/t1/belief"} <= origins
    map_view = next(v for v in _views(tree) if v["self"]["ViewBlueprint:display_name"][0].startswith("8x8 map"))
    assert map_view["ViewContents"]["ViewContents:query"] == ["+ /map/**", "+ /targets/t0/map/**", "+ /targets/t1/map/**"]
    colours = {e: rrd[e]["Points2D:colors"][0][0] for e in ("/targets/t0/map/target", "/targets/t1/map/target")}
    assert len(set(colours.values())) == 2  # each target its own colour


FIELDS = {  # what RerunLog reads of each message type
    OBSERVATION_TYPE: ("target_id", "episode", "step", "state", "row", "col", "position.x", "position.y",
                       "sensor_position.x", "sensor_position.y", "detections"),
    BELIEF_TYPE: ("target_id", "episode", "step", "status", "status_detail", "values", "marginals", "thresholds"),
    ACTION_TYPE: ("target_id", "episode", "step", "action", "planner", "value_estimate", "planning_time"),
    DECISION_TYPE: ("target_id", "episode", "attribute", "value", "confidence", "steps", "cost", "outcome_name"),
    GROUND_TRUTH_TYPE: ("target_id", "episode", "model_name", "attribute_names", "attribute_values"),
}


def test_truncated_bag_is_viewed_up_to_the_damage(tmp_path):
    """A bag the recorder did not finish is read through the reader that skips damage."""
    from activeclass_ros.viz.convert import decoded_messages
    source, path = read_bag(BAGS / "intruder.mcap"), tmp_path / "cut.mcap"
    with BagWriter(path, metadata=source.metadata, chunk_size=1024) as writer:  # many small chunks
        ids = {c.id: writer.add_topic(c.topic, c.type_name, definition=c.definition, channel_metadata=c.metadata)
               for c in source.channels.values()}
        for m in source.messages():
            writer.write(ids[m.channel.id], m.data, m.log_time, m.publish_time)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])  # the recorder was killed half way
    bag = read_bag(path)
    assert not bag.complete
    readable = sum(1 for _ in bag.messages(*FIELDS))
    assert 0 < readable < 114
    assert len(list(decoded_messages(bag, FIELDS))) == readable
    result = bag_to_rrd(read_bag(path), tmp_path / "cut.rrd")
    assert result.messages == readable
    observations = [bag.decode(m) for m in read_bag(path).messages(OBSERVATION_TYPE)]
    rrd = read_rrd(tmp_path / "cut.rrd")
    assert len(rrd["/targets/t0/map/target"]["Points2D:positions"]) == len(observations)


def test_cli_view_writes_rrd(tmp_path, capsys):
    out = tmp_path / "x.rrd"
    assert main(["view", str(BAGS / "medical.mcap"), "--rrd", str(out)]) == 0
    assert "78 messages of 1 target" in capsys.readouterr().out
    assert len(read_rrd(out)["/targets/t0/belief/1"]["Scalars:scalars"]) == 24 + 6  # 24 beliefs, 6 gaps


def test_view_without_observations_is_one_clear_error(tmp_path):
    path = copy_bag(BAGS / "medical.mcap", tmp_path / "no_obs.mcap",
                    keep=lambda m: m.channel.type_name != OBSERVATION_TYPE)
    with pytest.raises(BagError, match="view needs them"):
        bag_to_rrd(read_bag(path), tmp_path / "x.rrd")


def _count(image: np.ndarray, colour, tolerance: int = 12) -> int:
    return int(np.all(np.abs(image[..., :3].astype(int) - np.array(colour)) <= tolerance, axis=-1).sum())


def _listening_addresses(port: int) -> set[str]:
    """Local addresses (hex, as /proc/net/tcp{,6} write them) of the TCP sockets listening on ``port``."""
    addresses = set()
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, local_port = local.split(":")
            if state == "0A" and int(local_port, 16) == port:  # 0A: LISTEN
                addresses.add(address)
    return addresses


@pytest.mark.slow
def _processes_with(argument_bytes: str) -> list[int]:
    """Pids whose NUL-separated command line contains ``argument_bytes``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if argument_bytes.encode() in (entry / "cmdline").read_bytes():
                    found.append(int(entry.name))
            except OSError:  # exited meanwhile
                pass
    return found


def test_headless_screenshot_shows_grid_colours_and_plots(intruder_rrd, tmp_path, monkeypatch):
    if not vulkan_available():
        pytest.skip("no Vulkan driver for the headless rerun viewer: install mesa-vulkan-drivers "
                    "(scripts/system_deps.sh)")
    try:
        viewer_executable()
    except ViewerUnavailable as err:
        pytest.skip(str(err))
    from PIL import Image
    from activeclass_ros.viz import screenshot

    listening: list[set[str]] = []
    ports: list[int] = []
    spawn = screenshot.spawn_headless_viewer

    def spawn_and_look(port: int):
        process = spawn(port)
        listening.append(_listening_addresses(port))
        ports.append(port)
        return process

    monkeypatch.setattr(screenshot, "spawn_headless_viewer", spawn_and_look)
    png = screenshot_rrd(intruder_rrd, tmp_path / "view.png")
    assert listening == [{"0100007F"}], listening  # 127.0.0.1 only, not 0.0.0.0 or ::
    # the viewer is gone, the binary the venv's `rerun` launcher started included (it used to outlive it)
    assert _processes_with(f"--port\0{ports[0]}\0") == [], "the headless viewer was left running"
    image = np.asarray(Image.open(png).convert("RGB"))
    height, width, _ = image.shape
    left, right = image[:, : width // 2], image[:, width // 2:]
    for colour in (OBSTACLE_COLOUR, SENSITIVE_COLOUR, HIDING_COLOUR):  # the map, on the left
        assert _count(left, colour) > 500, f"map colour {colour} not drawn"
    from activeclass_ros.viz.scene import VALUE_COLOURS
    for colour in VALUE_COLOURS[:2]:  # the two classes' belief curves and bars, on the right
        assert _count(right, colour, 20) > 200, f"plot colour {colour} not drawn"


def test_live_logger_takes_rclpy_messages(tmp_path):
    """The classifier's live logger takes rclpy messages and logs them like ``view``."""
    msg = pytest.importorskip("activeclass_msgs.msg", reason="activeclass_msgs not built; run scripts/build_msgs.sh")
    from activeclass_ros.domains.scenarios import load_problem
    from activeclass_ros.viz.live import LiveRerunLogger, type_name_of

    assert type_name_of(msg.Belief()) == BELIEF_TYPE
    logger = LiveRerunLogger.open(load_problem("intruder"), str(tmp_path / "live.rrd"), send_period=0.0)
    for step in range(4):
        observation = msg.TargetObservation(target_id="t0", episode=1, step=step, state=f"r3c{step}", row=3, col=step)
        observation.position.x, observation.position.y = step + 0.5, 3.5
        logger.log(observation, time_ns=10**18 + step * 10**8)
        logger.log(msg.Belief(target_id="t0", episode=1, step=step, attribute="class", values=["human", "animal"],
                              marginals=[0.5 + step / 10, 0.5 - step / 10], thresholds=[0.9, 0.9]),
                   time_ns=10**18 + step * 10**8 + 1)
    logger.log(msg.ClassificationDecision(target_id="t0", episode=1, attribute="class", value="human", steps=3,
                                          confidence=0.8, outcome_name="CLASSIFIED"), time_ns=10**18 + 10**9)
    logger.close()
    rrd = read_rrd(tmp_path / "live.rrd")
    humans = rrd["/targets/t0/belief/human"]
    assert [v[0] for v in humans["Scalars:scalars"] if not np.isnan(v[0])] == pytest.approx([0.5, 0.6, 0.7, 0.8])
    assert humans["step"][-4:] == [0, 1, 2, 3] and set(humans["episode"]) == {1}
    assert len(rrd["/targets/t0/map/trail"]["LineStrips2D:strips"]) == 4
    decision = rrd["/targets/t0/belief/decisions/CLASSIFIED_human"]
    assert decision["Scalars:scalars"] == [[0.8]] and decision["step"] == [3]
    with pytest.raises(ValueError, match="rerun sink"):
        LiveRerunLogger.open(load_problem("intruder"), "nowhere")


@pytest.mark.ros
@pytest.mark.slow
def test_live_recording_equals_view_of_the_bag(tmp_path):
    """``demo --record --rerun``: the classifier's live recording and ``view`` of the bag have the
    same entities, timelines, blueprint and belief rows (two targets, so two subtrees)."""
    pytest.importorskip("rclpy", reason="ROS 2 wheels not installed; run scripts/build_msgs.sh")
    pytest.importorskip("activeclass_msgs.msg", reason="activeclass_msgs not built; run scripts/build_msgs.sh")
    bag, live, offline = tmp_path / "run.mcap", tmp_path / "live.rrd", tmp_path / "view.rrd"
    demo = subprocess.run([sys.executable, "-m", "activeclass_ros.cli", "demo", "--scenario", "intruder",
                           "--planner", "exact", "--episodes", "3", "--targets", "2", "--deadline", "0",
                           "--record", str(bag), "--rerun", str(live)], capture_output=True, text=True, timeout=240)
    assert demo.returncode == 0, demo.stdout + demo.stderr
    assert main(["view", str(bag), "--rrd", str(offline)]) == 0
    # the classifier never sees the ground truth: its decisions are not judged right or wrong
    assert timelines_of(live) == {unjudged(e): t for e, t in timelines_of(offline).items()}
    assert {e.split("/")[2] for e in timelines_of(live) if e.startswith("/targets/")} == {"t0", "t1"}
    live_rows, offline_rows = read_rrd(live), read_rrd(offline)
    assert set(live_rows) == {unjudged(e) for e in offline_rows}
    for target in ("t0", "t1"):
        for entity in (f"/targets/{target}/belief/human", f"/targets/{target}/map/target"):
            for column in ("episode", "step"):
                assert live_rows[entity][column] == offline_rows[entity][column], (entity, column)
    assert blueprint_of(live) == unjudged(blueprint_of(offline))


def unjudged(tree):
    """An entity path, or a :func:`blueprint_of` tree, as it is without ground truths: no verdict
    in a decision's name or a plot's title."""
    if isinstance(tree, dict):
        return {k: unjudged(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [unjudged(v) for v in tree]
    if isinstance(tree, str):
        return re.sub(r"(_right|_wrong)$|: (right|WRONG), truth .*$|, truth .*$", "", tree)
    return tree


def test_an_interactive_viewer_listens_on_loopback_and_without_a_display_says_why(monkeypatch):
    """rerun's own spawn() binds every interface; ours passes --bind 127.0.0.1, and where no
    display is (here) it reports that instead of logging into a viewer that is gone."""
    try:
        viewer_executable()
    except ViewerUnavailable as err:
        pytest.skip(str(err))
    from activeclass_ros.viz import viewer

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    commands = []
    start = viewer._start

    def start_and_note(command):
        commands.append(command)
        return start(command)

    monkeypatch.setattr(viewer, "_start", start_and_note)
    port = viewer.free_port()
    with pytest.raises(ViewerUnavailable, match="neither DISPLAY nor WAYLAND_DISPLAY"):
        viewer.spawn_viewer(port)
    assert commands and commands[0][1:] == ["--bind", "127.0.0.1", "--port", str(port)], commands
    assert _processes_with(f"--port\0{port}\0") == [], "the failed viewer was left running"


def test_a_viewer_already_listening_is_used_not_started_again(monkeypatch):
    import socket

    from activeclass_ros.viz import viewer

    monkeypatch.setattr(viewer, "_start", lambda command: pytest.fail(f"started {command}"))
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        assert viewer.spawn_viewer(port) == f"rerun+http://127.0.0.1:{port}/proxy"


def test_decisions_are_judged_against_the_ground_truth_and_ends_say_why(tmp_path, intruder_rrd):
    """wildlife, with episode 1's ground truth changed to kangaroo+kangaroo so that its decision
    (other+other) is wrong: a red cross named WRONG, a WARN line, the verdict in the episode plot's
    title, episode 0 right; intruder's UNSAFE ends name the state entered (r1c1, in the sensitive
    zone) and its HORIZON ends the bound H = 6."""
    from activeclass_ros.viz.rerun_log import WRONG_COLOUR, WRONG_MARKER
    source = read_bag(BAGS / "wildlife.mcap")

    def data(message) -> bytes:
        if message.channel.type_name != GROUND_TRUTH_TYPE or source.decode(message).episode != 1:
            return message.data
        truth = source.decode(message)
        truth.model_name, truth.attribute_values = "kangaroo+kangaroo", ["kangaroo+kangaroo", "kangaroo", "kangaroo"]
        return source.encode(truth, GROUND_TRUTH_TYPE)

    with BagWriter(tmp_path / "wrong.mcap", metadata=source.metadata) as writer:
        ids = {c.id: writer.add_topic(c.topic, c.type_name, definition=c.definition, channel_metadata=c.metadata)
               for c in source.channels.values()}
        for m in source.messages():
            writer.write(ids[m.channel.id], data(m), m.log_time, m.publish_time)
    bag_to_rrd(read_bag(tmp_path / "wrong.mcap"), tmp_path / "wildlife.rrd")
    rrd = read_rrd(tmp_path / "wildlife.rrd")
    wrong = r"/targets/t0/belief/decisions/CLASSIFIED_other\+other_wrong"  # rerun escapes the "+"
    right = r"/targets/t0/belief/decisions/CLASSIFIED_other\+kangaroo_right"
    assert (rrd[wrong]["episode"], rrd[wrong]["Scalars:scalars"]) == ([1], [[pytest.approx(0.970, abs=1e-3)]])
    assert (rrd[right]["episode"], rrd[right]["Scalars:scalars"]) == ([0], [[pytest.approx(0.922, abs=1e-3)]])
    style = rrd[f"static:{wrong}"]
    assert style["SeriesPoints:names"][0] == ["decision: CLASSIFIED joint=other+other, WRONG"]
    assert style["SeriesPoints:markers"][0] == [list(rr_marker_names()).index(WRONG_MARKER) + 1]
    assert style["SeriesPoints:colors"][0] == [int.from_bytes(bytes([*WRONG_COLOUR, 255]), "big")]
    log = dict(zip(map(tuple, rrd["/targets/t0/log"]["TextLog:text"]), rrd["/targets/t0/log"]["TextLog:level"]))
    line = "episode 1: CLASSIFIED other+other (0.970) after 5 steps: WRONG, truth kangaroo+kangaroo, cost 5"
    assert log[(line,)] == ["WARN"]
    title = [v for v in _views(blueprint_of(tmp_path / "wildlife.rrd"))
             if v["self"]["ViewBlueprint:class_identifier"] == ["TimeSeries"]][0]["self"]["ViewBlueprint:display_name"]
    assert title == ["t0, episode 1: CLASSIFIED other+other (0.970) after 5 steps: WRONG, truth kangaroo+kangaroo"]

    texts = [t[0] for t in read_rrd(intruder_rrd)["/targets/t0/log"]["TextLog:text"]]
    assert "episode 1: UNSAFE after 6 steps: entered r1c1, outside B_safe, truth animal, cost 8" in texts
    assert ("episode 2: HORIZON_REACHED after 6 steps: all H = 6 steps used, no value reached its lambda "
            "(largest belief 0.899), truth animal, cost 8") in texts
    assert "episode 3: CLASSIFIED animal (0.968) after 2 steps: right, truth animal, cost 2" in texts


def rr_marker_names():
    """rerun's marker shapes in the order of their enum values (1, 2, ...)."""
    from rerun.components import MarkerShape
    return [m.name for m in MarkerShape]


def test_lambda_lines_take_their_class_colour_and_unsafe_states_are_labelled(tmp_path):
    """medical: lambda 0.8 covers disease 1 alone, 0.7 disease 2: each line in its class's colour (both
    were grey); the stage timeline names s3 unsafe, in a colour of its own."""
    from activeclass_ros.viz.rerun_log import UNSAFE_STATE_COLOURS
    from activeclass_ros.viz.scene import VALUE_COLOURS
    bag_to_rrd(read_bag(BAGS / "medical.mcap"), tmp_path / "medical.rrd")
    rrd = read_rrd(tmp_path / "medical.rrd")
    rgba = lambda c: int.from_bytes(bytes([*c, 255]), "big")  # noqa: E731
    assert rrd["static:/targets/t0/belief/lambda_0.8"]["SeriesLines:colors"][0] == [rgba(VALUE_COLOURS[0])]
    assert rrd["static:/targets/t0/belief/lambda_0.7"]["SeriesLines:colors"][0] == [rgba(VALUE_COLOURS[1])]
    stages = rrd["static:/targets/t0/stage"]
    assert stages["StateConfiguration:values"][0] == ["s1", "s2", "s3"]
    assert stages["StateConfiguration:labels"][0] == ["s1", "s2", "s3 (unsafe)"]
    colours = stages["StateConfiguration:colors"][0]
    assert len(set(colours)) == 3 and colours[2] == rgba(UNSAFE_STATE_COLOURS[0])
    texts = [t[0] for t in rrd["/targets/t0/log"]["TextLog:text"]]
    assert "episode 3: UNSAFE after 4 steps: entered s3, outside B_safe, truth 1, cost 9" in texts

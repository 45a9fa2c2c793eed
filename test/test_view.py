"""Bag -> rerun conversion: the .rrd read back has the logged values; a headless screenshot.

The screenshot test needs a Vulkan driver (Debian's mesa-vulkan-drivers, installed by
scripts/system_deps.sh) and skips with that reason where it is missing.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from activeclass_ros.bag import BagError, read_bag
from activeclass_ros.online.interface import ACTION_TYPE, BELIEF_TYPE, DECISION_TYPE, GROUND_TRUTH_TYPE, OBSERVATION_TYPE
from activeclass_ros.cli import main
from activeclass_ros.viz.convert import bag_to_rrd
from activeclass_ros.viz.scene import HIDING_COLOUR, OBSTACLE_COLOUR, SENSITIVE_COLOUR
from activeclass_ros.viz.screenshot import ScreenshotUnavailable, screenshot_rrd, viewer_executable, vulkan_available

BAGS = Path(__file__).resolve().parents[1] / "bags"


def read_rrd(path: Path) -> dict[str, dict[str, list]]:
    """``entity -> column -> values`` of the recording store (temporal rows, in time order)."""
    columns: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    static: dict[str, dict[str, list]] = defaultdict(dict)
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        target = static if chunk.is_static else columns
        for name in batch.schema.names:
            if ":" in name or name == "time":
                column = batch.column(name)
                values = column.cast("int64").to_pylist() if name == "time" else column.to_pylist()
                if chunk.is_static:
                    target[chunk.entity_path][name] = values
                else:
                    target[chunk.entity_path][name].extend(values)
    return {**{f"static:{k}": v for k, v in static.items()}, **columns}


@pytest.fixture(scope="module")
def intruder_rrd(tmp_path_factory):
    path = tmp_path_factory.mktemp("view") / "intruder.rrd"
    bag_to_rrd(read_bag(BAGS / "intruder.mcap"), path)
    return path


def test_rrd_has_the_logged_values(intruder_rrd):
    bag = read_bag(BAGS / "intruder.mcap")
    rrd = read_rrd(intruder_rrd)
    beliefs = [bag.decode(m) for m in sorted(bag.of_type(BELIEF_TYPE), key=lambda m: m.log_time)]
    for j, value in enumerate(beliefs[0].values):
        logged = [v[0] for v in rrd[f"/belief/t0/{value}"]["Scalars:scalars"]]
        gaps = sum(o.step == 0 for o in (bag.decode(m) for m in bag.of_type(OBSERVATION_TYPE)))
        assert sum(np.isnan(logged)) == gaps  # one gap before each episode
        assert [v for v in logged if not np.isnan(v)] == pytest.approx([b.marginals[j] for b in beliefs])
        assert set(v[0] for v in rrd[f"/belief/t0/threshold_{value}"]["Scalars:scalars"]) == {beliefs[0].thresholds[j]}
    observations = [bag.decode(m) for m in sorted(bag.of_type(OBSERVATION_TYPE), key=lambda m: m.log_time)]
    positions = np.array([p[0] for p in rrd["/map/t0/target"]["Points2D:positions"]])
    assert positions == pytest.approx(np.array([[o.position.x, o.position.y] for o in observations]))
    trails = rrd["/map/t0/trail"]["LineStrips2D:strips"]
    assert [len(t[0]) for t in trails] == [o.step + 1 for o in observations]
    texts = rrd["/log"]["TextLog:text"]
    n_text = sum(len(bag.of_type(t)) for t in (ACTION_TYPE, DECISION_TYPE, GROUND_TRUTH_TYPE))
    n_text += sum(o.step == 0 for o in observations)
    assert len(texts) == n_text
    decisions = [bag.decode(m) for m in bag.of_type(DECISION_TYPE)]
    assert sum("CLASSIFIED class=" in t[0] for t in texts) == sum(d.outcome_name == "CLASSIFIED" for d in decisions)
    grid = np.array(rrd["static:/map/grid"]["Image:buffer"][0], dtype=np.uint8)
    assert grid.size == 8 * 8 * 3
    assert [len(bars) for bars in rrd["/bars/t0"]["Boxes2D:half_sizes"]] == [len(b.values) for b in beliefs]


def test_medical_has_stage_and_treatment_timelines(tmp_path):
    bag = read_bag(BAGS / "medical.mcap")
    bag_to_rrd(bag, tmp_path / "medical.rrd")
    rrd = read_rrd(tmp_path / "medical.rrd")
    assert not any(entity.startswith("/map") for entity in rrd)
    stages = [v[0] for v in rrd["/timeline/t0/stage"]["Scalars:scalars"]]
    observations = [bag.decode(m) for m in sorted(bag.of_type(OBSERVATION_TYPE), key=lambda m: m.log_time)]
    assert stages == [{"s1": 1, "s2": 2, "s3": 3}[o.state] for o in observations]
    treatments = [v[0] for v in rrd["/timeline/t0/treatment"]["Scalars:scalars"]]
    actions = [bag.decode(m) for m in sorted(bag.of_type(ACTION_TYPE), key=lambda m: m.log_time)]
    assert treatments == [{"a1": 1, "a2": 2, "a3": 3}[a.action] for a in actions]


def test_wildlife_draws_uav_and_animals(tmp_path):
    bag = read_bag(BAGS / "wildlife.mcap")
    bag_to_rrd(bag, tmp_path / "wildlife.rrd")
    rrd = read_rrd(tmp_path / "wildlife.rrd")
    observations = [bag.decode(m) for m in sorted(bag.of_type(OBSERVATION_TYPE), key=lambda m: m.log_time)]
    uav = np.array([p[0] for p in rrd["/map/t0/uav"]["Points2D:positions"]])
    assert uav == pytest.approx(np.array([[o.sensor_position.x, o.sensor_position.y] for o in observations]))
    animals = rrd["/map/t0/animals"]["Points2D:positions"]
    assert [len(a) for a in animals] == [len(o.detections) for o in observations]
    assert "Image:buffer" in rrd["static:/map/grid"]


def test_cli_view_writes_rrd(tmp_path, capsys):
    out = tmp_path / "x.rrd"
    assert main(["view", str(BAGS / "medical.mcap"), "--rrd", str(out)]) == 0
    assert out.stat().st_size > 1000
    assert "messages of 1 target" in capsys.readouterr().out


def test_view_without_observations_is_one_clear_error(tmp_path):
    from test_replay import copy_bag
    path = copy_bag(BAGS / "medical.mcap", tmp_path / "no_obs.mcap",
                    keep=lambda m: m.channel.type_name != OBSERVATION_TYPE)
    with pytest.raises(BagError, match="view needs them"):
        bag_to_rrd(read_bag(path), tmp_path / "x.rrd")


def _count(image: np.ndarray, colour, tolerance: int = 12) -> int:
    return int(np.all(np.abs(image[..., :3].astype(int) - np.array(colour)) <= tolerance, axis=-1).sum())


@pytest.mark.slow
def test_headless_screenshot_shows_grid_colours_and_plots(intruder_rrd, tmp_path):
    if not vulkan_available():
        pytest.skip("no Vulkan driver for the headless rerun viewer: install mesa-vulkan-drivers "
                    "(scripts/system_deps.sh)")
    try:
        viewer_executable()
    except ScreenshotUnavailable as err:
        pytest.skip(str(err))
    from PIL import Image

    png = screenshot_rrd(intruder_rrd, tmp_path / "view.png")
    image = np.asarray(Image.open(png).convert("RGB"))
    height, width, _ = image.shape
    left, right = image[:, : width // 2], image[:, width // 2:]
    for colour in (OBSTACLE_COLOUR, SENSITIVE_COLOUR, HIDING_COLOUR):  # the map, on the left
        assert _count(left, colour) > 500, f"map colour {colour} not drawn"
    from activeclass_ros.viz.rerun_log import PALETTE
    for colour in PALETTE[:2]:  # the two classes' belief curves and bars, on the right
        assert _count(right, colour, 20) > 200, f"plot colour {colour} not drawn"


def test_live_logger_draws_what_view_draws(tmp_path):
    """The classifier's live logger takes rclpy messages and logs the same entities."""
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
    logger.log(msg.ClassificationDecision(target_id="t0", episode=1, attribute="class", value="human",
                                          outcome_name="CLASSIFIED"), time_ns=10**18 + 10**9)
    logger.close()
    rrd = read_rrd(tmp_path / "live.rrd")
    humans = [v[0] for v in rrd["/belief/t0/human"]["Scalars:scalars"] if not np.isnan(v[0])]
    assert humans == pytest.approx([0.5, 0.6, 0.7, 0.8])
    assert len(rrd["/map/t0/trail"]["LineStrips2D:strips"]) == 4
    assert any("CLASSIFIED class=human" in t[0] for t in rrd["/log"]["TextLog:text"])
    with pytest.raises(ValueError, match="rerun sink"):
        LiveRerunLogger.open(load_problem("intruder"), "nowhere")

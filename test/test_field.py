"""Field input without ROS: the georeference, Nav2 maps, the position feed and the mismatch policy
(domains/georef.py, domains/nav2_map.py, online/positions.py, the tracker's mismatch_limit)."""

from __future__ import annotations

import numpy as np
import pytest

from activeclass_ros.core.model import ModelError
from activeclass_ros.core.outcome import Outcome
from activeclass_ros.domains.georef import Georeference
from activeclass_ros.domains.nav2_map import load_nav2_map
from activeclass_ros.domains.scenarios import load_problem
from activeclass_ros.online.positions import PositionFeed, PositionInput, PositionRejected, PositionReport
from activeclass_ros.online.tracking import BeliefStatus

from loop_helpers import arrival_now

#: The default intruder map (config/scenarios/intruder.yaml) as obstacles: '#'.
INTRUDER_ROWS = ["GG......", "GG.##...", "...##...", ".....S..", ".##.....", ".##.....", ".....##.", ".....##H"]
#: The "Done when" georeference: 2 m cells, lower-left corner at (10, -5).
FIELD = Georeference(2.0, (10.0, -5.0), 8, 8)


def write_map(directory, rows, *, name="site", resolution=2.0, origin=(10.0, -5.0), negate=0, fmt="P5",
              free=254, occupied=0, unknown=205):
    """A map_server map of ASCII ``rows`` ('#' occupied, '?' unknown, anything else free)."""
    shade = {"#": occupied, "?": unknown}
    pixels = [[shade.get(ch, free) for ch in row] for row in rows]
    if negate:
        pixels = [[255 - v for v in row] for row in pixels]
    height, width = len(rows), len(rows[0])
    if fmt == "P5":
        image = f"{name}.pgm"
        (directory / image).write_bytes(f"P5\n# made by the test\n{width} {height}\n255\n".encode()
                                        + bytes(v for row in pixels for v in row))
    elif fmt == "P2":
        image = f"{name}.pgm"
        (directory / image).write_text(f"P2\n{width} {height}\n255\n" + "\n".join(" ".join(map(str, r)) for r in pixels))
    else:
        from PIL import Image
        image = f"{name}.png"
        Image.fromarray(np.array(pixels, dtype=np.uint8), mode="L").convert("RGB").save(directory / image)
    path = directory / f"{name}.yaml"
    path.write_text(f"image: {image}\nresolution: {resolution}\norigin: [{origin[0]}, {origin[1]}, 0.0]\n"
                    f"negate: {negate}\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return path


SITE_PLACES = {"sensitive": "{cells: [[0, 0], [0, 1], [1, 0], [1, 1]]}", "hiding": "{point: [25.0, -4.0]}",
               "start": "{cell: [3, 5]}"}


def site_problem(map_path):
    import yaml
    overrides = {"map_file": str(map_path), **{k: yaml.safe_load(v) for k, v in SITE_PLACES.items()}}
    return load_problem("intruder", overrides)


# ------------------------------------------------------------------------------------------ georeference
def test_cells_cover_half_open_squares_with_row_0_in_the_north():
    # cell (row, col) covers x in [10 + 2 col, 12 + 2 col), y in [-5 + 2 (7 - row), -3 + 2 (7 - row))
    assert FIELD.cell_of(10.0, -5.0) == (7, 0)  # the lower-left corner: the south-western cell
    assert FIELD.cell_of(11.99, -3.01) == (7, 0)
    assert FIELD.cell_of(12.0, -5.0) == (7, 1) and FIELD.cell_of(10.0, -3.0) == (6, 0)
    assert FIELD.cell_of(25.9, 10.9) == (0, 7)  # the north-eastern cell
    for x, y in ((26.0, 0.0), (9.999, 0.0), (15.0, 11.0), (15.0, -5.001)):  # east and north borders are outside
        assert FIELD.cell_of(x, y) is None
    assert FIELD.centre((7, 0)) == (11.0, -4.0) and FIELD.centre((0, 7)) == (25.0, 10.0)
    rng = np.random.default_rng(0)
    for row, col in rng.integers(0, 8, size=(50, 2)):
        cx, cy = FIELD.centre((row, col))
        dx, dy = rng.uniform(-0.999, 0.999, size=2)  # anywhere inside the cell
        assert FIELD.cell_of(cx + dx, cy + dy) == (row, col)


def test_polygon_cells_are_those_whose_centre_is_inside():
    # the square x in [10, 14], y in [7, 11] holds the centres of the north-western 2x2 cells
    assert FIELD.polygon_cells([[10, 7], [14, 7], [14, 11], [10, 11]]) == [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert FIELD.polygon_cells([[10, 7], [14, 11], [10, 11]]) == [(0, 0)]  # a triangle: (0, 1)'s centre is on the edge
    with pytest.raises(ModelError, match="at least three"):
        FIELD.polygon_cells([[0, 0], [1, 1]])


def test_a_bad_georeference_is_one_error():
    with pytest.raises(ModelError, match="resolution"):
        Georeference(0.0, (0.0, 0.0), 2, 2)
    with pytest.raises(ModelError, match="origin"):
        Georeference(1.0, (float("nan"), 0.0), 2, 2)


# ------------------------------------------------------------------------------------------ Nav2 maps
@pytest.mark.parametrize("fmt", ["P5", "P2", "PNG"])
def test_a_map_server_map_reads_as_its_obstacles_and_georeference(tmp_path, fmt):
    rows = [r.replace("G", ".").replace("S", ".").replace("H", ".") for r in INTRUDER_ROWS]
    rows[7] = "?....##."  # an unknown cell is not free
    site = load_nav2_map(write_map(tmp_path, rows, fmt=fmt))
    assert site.georeference == FIELD
    assert site.blocked.tolist() == [[ch in "#?" for ch in row] for row in rows]


def test_negate_and_the_thresholds_follow_map_server(tmp_path):
    rows = ["#.", ".?"]
    normal = load_nav2_map(write_map(tmp_path, rows, name="a"))
    negated = load_nav2_map(write_map(tmp_path, rows, name="b", negate=1))  # the shades inverted and negate: 1
    assert normal.blocked.tolist() == negated.blocked.tolist() == [[True, False], [False, True]]
    # shade 160: occupancy 1 - 160/255 = 0.37, between free_thresh and occupied_thresh: unknown, not free
    grey = load_nav2_map(write_map(tmp_path, ["#."], name="c", free=160))
    assert grey.blocked.tolist() == [[True, True]]


@pytest.mark.parametrize("text, message", [
    ("image: m.pgm\nresolution: 1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\n", "missing free_thresh"),
    ("image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n",
     "resolution -1"),
    ("image: m.pgm\nresolution: 1\norigin: [0, 0, 0.5]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "yaw"),
    ("image: gone.pgm\nresolution: 1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n",
     "cannot read"),
    ("image: m.pgm\nresolution: 1\norigin: [0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "origin"),
    ("[1, 2]\n", "top level"),
])
def test_a_bad_map_file_is_one_clear_error(tmp_path, text, message):
    (tmp_path / "m.pgm").write_bytes(b"P5\n2 2\n255\n\x00\x00\xfe")  # one pixel short
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with pytest.raises(ModelError, match=message) as err:
        load_nav2_map(path)
    assert "\n" not in str(err.value)


def test_a_cut_pgm_is_an_error(tmp_path):
    path = write_map(tmp_path, ["..", ".."])
    (tmp_path / "site.pgm").write_bytes(b"P5\n2 2\n255\n\x00\x00\xfe")
    with pytest.raises(ModelError, match="3 pixels, the header says 2x2"):
        load_nav2_map(path)


def test_the_intruder_on_a_site_map_is_the_same_world_as_its_ascii_map(tmp_path):
    """The default map drawn as a Nav2 map, with the special cells as cells and a metric point: the
    same model as the ASCII scenario (same states, transitions, task), and the map's georeference."""
    rows = [r.replace("G", ".").replace("S", ".").replace("H", ".") for r in INTRUDER_ROWS]
    site = site_problem(write_map(tmp_path, rows))
    ascii = load_problem("intruder")
    assert site.layout.georeference == FIELD and ascii.layout.georeference is None
    assert site.model.states == ascii.model.states and site.layout.ascii_rows() == INTRUDER_ROWS
    assert np.array_equal(site.model.transitions.prob, ascii.model.transitions.prob)
    assert site.task == ascii.task


def test_free_pockets_of_a_site_map_are_not_states_and_bad_places_are_errors(tmp_path):
    rows = [r.replace("G", ".").replace("S", ".").replace("H", ".") for r in INTRUDER_ROWS]
    rows[7] = ".....#.#"  # (7, 6): free, walled in by (6, 6), (7, 5) and (7, 7)
    path = write_map(tmp_path, rows)
    overrides = {"map_file": str(path), "sensitive": {"cells": [[0, 0]]}, "hiding": {"cell": [7, 0]},
                 "start": {"point": [21.0, 1.0]}}  # (21, 1) is in cell (4, 5)
    problem = load_problem("intruder", overrides)
    assert problem.layout.start == (4, 5)
    names = problem.model.states
    assert "r7c6" not in names and "r7c7" not in names and "r6c7" in names
    with pytest.raises(ModelError, match="hiding cell .7, 6. is not a free cell"):
        load_problem("intruder", {**overrides, "hiding": {"cell": [7, 6]}})
    with pytest.raises(ModelError, match="outside the map"):
        load_problem("intruder", {**overrides, "start": {"point": [0.0, 0.0]}})
    with pytest.raises(ModelError, match="with map_file, set sensitive"):
        load_problem("intruder", {"map_file": str(path)})
    with pytest.raises(ModelError, match="needs a map_file"):
        load_problem("intruder", {"start": {"point": [1.0, 1.0]}})


# ------------------------------------------------------------------------------------------ position feed
@pytest.fixture(scope="module")
def intruder():
    return load_problem("intruder")


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_the_feed_checks_frame_map_and_obstacles(intruder):
    from activeclass_ros.online.tracking import Tracker

    feed = PositionFeed(intruder, FIELD, "map", 30.0, Clock())
    tracker = Tracker(intruder, lambda _: None)
    off_centre = feed.report(PositionReport("t0", 21.77, 4.41, frame_id="map"), tracker)  # in cell (3, 5)
    assert (off_centre.row, off_centre.col, off_centre.state, off_centre.step) == (3, 5, "r3c5", 0)
    for position, why in ((PositionReport("t0", 21.0, 4.0, frame_id="odom"), "frame 'odom', not 'map'"),
                          (PositionReport("t0", 21.0, 4.0), "frame '', not 'map'"),
                          (PositionReport("t0", 9.0, 4.0, frame_id="map"), "outside the map"),
                          (PositionReport("t0", 17.0, 8.0, frame_id="map"), r"cell \(1, 3\), an obstacle"),
                          (PositionReport("t0", float("nan"), 4.0, frame_id="map"), "not finite")):
        with pytest.raises(PositionRejected, match=why):
            feed.report(position, tracker)
    with pytest.raises(ValueError, match="does not take positions"):
        PositionFeed(load_problem("medical"), FIELD, "map", 30.0, Clock())


@pytest.fixture
def position_loop(planning_loops, intruder):
    def start(session_timeout=30.0, mismatch_limit=3):
        return planning_loops(problem=intruder, session_timeout=session_timeout,
                              positions=PositionInput(FIELD, "map", mismatch_limit))

    return start


def metric(cell, rng):
    x, y = FIELD.centre(cell)
    return x + rng.uniform(-0.95, 0.95), y + rng.uniform(-0.95, 0.95)


def test_free_running_positions_are_steps_under_the_action_in_force(position_loop, intruder):
    """A target walking the model under the classifier's actions, positions off-centre: each position
    one step with the published action as last_action, until the decision; later positions ignored."""
    loop, out = position_loop()
    rng = np.random.default_rng(4)
    state, stamp = intruder.state_from_name("r3c5"), 1.0
    for step in range(intruder.horizon + 3):
        loop.submit(arrival_now(PositionReport("t0", *metric(intruder.layout.state_cells[state], rng), frame_id="map",
                                          stamp=stamp)))
        assert out.wait(lambda: len(out.beliefs) == step + 1), out.logs
        if out.decisions:
            break
        assert out.wait(lambda: len(out.actions) == step + 1)
        action = out.actions[-1].action
        state, _ = intruder.sample_world(state, 0, action, rng)  # a human
        stamp += 0.2
    assert len(out.decisions) == 1 and out.decisions[0].outcome != Outcome.ABORTED
    steps = out.steps
    assert [s.step for s in steps] == list(range(len(steps)))
    assert [s.last_action for s in steps[1:]] == [intruder.action_names[a.action] for a in out.actions]
    for k in range(3):  # the decided id: counted and ignored, no new episode
        loop.submit(arrival_now(PositionReport("t0", *metric((3, 5), rng), frame_id="map", stamp=stamp + k + 1)))
    assert out.wait(lambda: loop.stats_copy().ignored == 3), (loop.stats_copy(), out.logs[-5:], out.beliefs[-4:])
    assert len(out.decisions) == 1 and len(out.steps) == len(steps)
    assert [b[1] for b in out.beliefs[-3:]] == [BeliefStatus.TERMINAL] * 3


def test_a_silent_decided_id_starts_a_new_episode(position_loop, intruder):
    loop, out = position_loop(session_timeout=0.3)
    loop.submit(arrival_now(PositionReport("t0", 21.2, 4.9, frame_id="map", stamp=1.0)))
    assert out.wait(lambda: out.decisions, timeout=10.0)  # the open episode expires: ABORTED
    assert out.decisions[0].outcome == Outcome.ABORTED
    loop.submit(arrival_now(PositionReport("t0", 21.2, 4.9, frame_id="map", stamp=2.0)))
    assert out.wait(lambda: len(out.steps) == 2)
    assert (out.steps[1].episode, out.steps[1].step) == (1, 0)


def test_a_jump_re_synchronises_and_repeated_jumps_end_model_mismatch(position_loop, intruder):
    loop, out = position_loop(mismatch_limit=2)
    cells = [(3, 5), (7, 0), (3, 5)]  # (3, 5) -> (7, 0): 9 cells in one step, impossible under every model
    for k, cell in enumerate(cells):
        loop.submit(arrival_now(PositionReport("t0", *FIELD.centre(cell), frame_id="map", stamp=1.0 + k)))
        assert out.wait(lambda: len(out.beliefs) == k + 1), out.logs
        if k == 1:
            session = loop.tracker.sessions["t0"]
            assert session.is_open and session.node.state == intruder.state_from_name("r7c0")
            assert np.allclose(session.node.belief, intruder.priors)  # the belief is kept
            assert out.beliefs[-1][1] == BeliefStatus.OK and "model mismatch 1" in out.beliefs[-1][2]
            assert out.wait(lambda: len(out.actions) == 2)  # still planned: the episode goes on
    assert out.decisions[-1].outcome == Outcome.MODEL_MISMATCH
    assert "2 steps impossible under every model (mismatch_limit 2)" in out.decisions[-1].detail
    assert loop.stats_copy().mismatches == 2


def test_rejected_positions_are_answered_counted_and_take_no_step(position_loop, intruder):
    loop, out = position_loop()
    loop.submit(arrival_now(PositionReport("t0", 21.2, 4.9, frame_id="map", stamp=1.0)))
    assert out.wait(lambda: out.actions)
    node = loop.tracker.sessions["t0"].node
    for k, position in enumerate((PositionReport("t0", 100.0, 4.0, frame_id="map", stamp=2.0),
                                  PositionReport("t0", 21.0, 4.0, frame_id="base_link", stamp=2.0))):
        loop.submit(arrival_now(position))
        assert out.wait(lambda: len(out.beliefs) == k + 2)
        assert out.beliefs[-1][1] == BeliefStatus.REJECTED
    assert loop.tracker.sessions["t0"].node is node and loop.stats_copy().rejected == 2
    loop.submit(arrival_now(PositionReport("t0", 21.2, 2.5, frame_id="map", stamp=3.0)))  # south: (4, 5)
    assert out.wait(lambda: len(out.steps) == 2)
    assert (out.steps[1].step, out.steps[1].state) == (1, "r4c5")

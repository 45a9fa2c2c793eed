"""Damage never hangs a tool and is always stated (issue 23): seeded random corruptions of a bag.

:mod:`bag_fuzz` runs 200 corruptions (byte flips in record headers, lengths, the chunk size
field, CRCs, chunk data and the summary; truncations; zeroed ranges; appended garbage) through
``bag info``, ``bag info --verify``, ``bag recover``, ``replay`` and ``view`` in one child
process, which this test kills when one call does not end within :data:`CALL_BOUND` seconds.
A handful of cases then run as the real ``activeclass`` command.
"""

from __future__ import annotations

import json
import queue
import random
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import bag_fuzz
from activeclass_ros.cli import EXIT_DATA_LOST, main

CASES = 200
#: Seconds one call of one tool on the ~18 kB sample may take (they take well under one).
CALL_BOUND = 30.0
HERE = Path(__file__).resolve().parent


def _lines(stream, out: queue.Queue) -> None:
    for line in stream:
        out.put(line)
    out.put(None)


@pytest.mark.slow
def test_200_corruptions_end_in_time_with_a_clear_answer():
    child = subprocess.Popen([sys.executable, str(HERE / "bag_fuzz.py"), "--cases", str(CASES)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_lines, args=(child.stdout, lines), daemon=True).start()
    answers, current = [], None
    try:
        while True:
            try:
                line = lines.get(timeout=CALL_BOUND + 60 * (current is None))  # imports before the first
            except queue.Empty:
                pytest.fail(f"no answer within {CALL_BOUND} s: {current}")
            if line is None:
                break
            row = json.loads(line)
            if "start" in row:
                current = row
            else:
                answers.append(row)
    finally:
        child.kill()
        child.wait()
    assert child.returncode in (0, -9), child.stderr.read()
    intact = [a for a in answers if a["case"] < 0]
    assert [a["status"] for a in intact] == [0] * len(bag_fuzz.TOOLS), intact  # the judge passes the sample
    damaged = [a for a in answers if a["case"] >= 0]
    assert len(damaged) == CASES * len(bag_fuzz.TOOLS)
    problems = [a for a in damaged if a["problem"]]
    assert not problems, "\n".join(json.dumps(p) for p in problems[:10])
    assert max(a["seconds"] for a in damaged) < CALL_BOUND
    statuses = {a["status"] for a in damaged}
    assert {0, 1, 2} <= statuses  # harmless, lossy and unreadable corruptions all occurred


def _sample(tmp_path: Path) -> bytes:
    bag_fuzz.sample_bag(tmp_path / "sample.mcap")
    return (tmp_path / "sample.mcap").read_bytes()


def _chunk_size_changed(data: bytes) -> bytes:
    """One byte of the first chunk's uncompressed-size field changed (issue 23: view hung forever)."""
    offset = next(o for o, opcode, _ in bag_fuzz.records(data) if opcode == bag_fuzz.OP_CHUNK)
    bad = bytearray(data)
    bad[offset + 9 + 16] ^= 0x40
    return bytes(bad)


def test_a_changed_chunk_size_field_is_a_stated_loss_in_seconds(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(_chunk_size_changed(_sample(tmp_path)))
    started = time.perf_counter()
    assert main(["view", str(bad), "--rrd", str(tmp_path / "bad.rrd")]) == EXIT_DATA_LOST
    assert time.perf_counter() - started < 10
    err = capsys.readouterr().err
    assert "decompresses to" in err and "not the" in err and "shown without it" in err and "lost " in err
    assert (tmp_path / "bad.rrd").is_file()


def test_the_real_command_on_damaged_bags(tmp_path):
    """The installed entry point, in its own process, for the issue's cases."""
    data = _sample(tmp_path)
    rng = random.Random(5)
    zeroed = bytearray(data)
    zeroed[4000:8096] = bytes(4096)
    third = [o for o, opcode, _ in bag_fuzz.records(data) if opcode == bag_fuzz.OP_CHUNK][2]
    cases = {"size": _chunk_size_changed(data), "zeroed": bytes(zeroed), "cut": data[:third + 100],  # in a chunk
             "appended": data + rng.randbytes(1000)}
    for name, content in cases.items():
        bag = tmp_path / f"{name}.mcap"
        bag.write_bytes(content)
        for argv in (["view", str(bag), "--rrd", str(tmp_path / f"{name}.rrd")],
                     ["bag", "recover", str(bag), "-o", str(tmp_path / f"{name}.recovered.mcap")]):
            run = subprocess.run([sys.executable, "-m", "activeclass_ros.cli", *argv], capture_output=True,
                                 text=True, timeout=120)
            expected = 0 if name == "appended" else EXIT_DATA_LOST  # appended bytes lose nothing
            assert run.returncode == expected, (name, argv[0], run.stdout, run.stderr)
            assert "Traceback" not in run.stderr
            if name == "appended":
                assert "1000 bytes after the end of the MCAP file" in run.stdout + run.stderr
            else:
                assert "lost " in run.stdout + run.stderr

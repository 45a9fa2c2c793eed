"""Seeded random corruptions of a small bag, run through every bag tool in one process.

``python test/bag_fuzz.py --cases N`` writes a sample bag (the episodes of ``bags/medical.mcap``
in 1 kB chunks, so a corruption hits one of many chunks), then for each case corrupts a copy
and calls the ``activeclass`` entry point (:func:`activeclass_ros.cli.main`, in process) with
``bag info``, ``bag info --verify``, ``bag recover``, ``replay`` and ``view --rrd``.  It prints one
JSON line per call -- case, corruption, tool, exit status, seconds, and what was wrong with the
answer (``problem``, empty when it was a clear one) -- so that the caller (``test_bag_fuzz.py``)
can kill it when a call does not end in time.

A clear answer: exit status 0, 1 (data lost, and what was said) or 2 (one error line); never an
internal error, a traceback or silence; and exit status 0 only when nothing was lost (every
message of the sample read, recovered, replayed or viewed).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import random
import shutil
import struct
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "bags" / "medical.mcap"
KINDS = ("header", "length", "chunk-size", "crc", "data", "summary", "truncate", "zero", "append", "anywhere")
TOOLS = ("info", "verify", "recover", "replay", "view")
_HEAD = struct.Struct("<BQ")
OP_CHUNK = 6


def sample_bag(path: Path) -> dict[str, int]:
    """The sample: ``bags/medical.mcap``'s messages in 1 kB chunks; returns what a complete read counts."""
    from activeclass_ros.bag import BagWriter, read_bag

    source = read_bag(SOURCE)
    with BagWriter(path, metadata=source.metadata, chunk_size=1024, flush_interval=float("inf")) as writer:
        ids = {c.id: writer.add_topic(c.topic, c.type_name, definition=c.definition, channel_metadata=c.metadata)
               for c in source.channels.values()}
        for m in source.messages():
            writer.write(ids[m.channel.id], m.data, m.log_time, m.publish_time)
    counts = read_bag(path).topic_counts()
    return {"messages": sum(counts.values()), "observations": counts["/activeclass/observation"]}


def records(data: bytes) -> list[tuple[int, int, int]]:
    """``(offset, opcode, record length)`` of every record of an intact MCAP file."""
    out, pos = [], 8
    while pos < len(data) - 8:
        opcode, length = _HEAD.unpack_from(data, pos)
        out.append((pos, opcode, 9 + length))
        pos += 9 + length
    return out


def corrupt(data: bytes, kind: str, rng: random.Random) -> tuple[bytes, str]:
    """A corrupted copy of ``data`` and what was done to it."""
    out = bytearray(data)
    layout = records(data)
    chunks = [r for r in layout if r[1] == OP_CHUNK]
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]

    def flip(at: int) -> str:
        bit = rng.randrange(8)
        out[at] ^= 1 << bit
        return f"bit {bit} of byte {at}"

    if kind == "header":  # opcode or length of a record
        offset, _, _ = rng.choice(layout)
        what = flip(offset + rng.randrange(9))
    elif kind == "length":  # a length inside a record: a string, the chunk's compressed size
        offset, opcode, length = rng.choice(chunks)
        at = offset + 9 + 32 + rng.randrange(4) if rng.random() < 0.5 else offset + 9 + 44 + rng.randrange(8)
        out[at] = rng.randrange(256)
        what = f"byte {at} := {out[at]}"
    elif kind == "chunk-size":  # the chunk's uncompressed-size field (issue 23: rerun's reader hung)
        offset, _, _ = rng.choice(chunks)
        at = offset + 9 + 16 + rng.randrange(8)
        out[at] = (out[at] + 1 + rng.randrange(255)) % 256
        what = f"uncompressed size byte {at} := {out[at]}"
    elif kind == "crc":  # a chunk's CRC, or the summary CRC in the footer
        if rng.random() < 0.7:
            offset, _, _ = rng.choice(chunks)
            what = flip(offset + 9 + 24 + rng.randrange(4))
        else:
            what = flip(len(data) - 8 - 4 + rng.randrange(4))
    elif kind == "data":  # the compressed records of a chunk
        offset, _, length = rng.choice(chunks)
        what = flip(offset + 9 + 60 + rng.randrange(length - 69))
    elif kind == "summary":
        what = flip(rng.randrange(summary_start, len(data)))
    elif kind == "truncate":
        cut = rng.randrange(1, len(data))
        return data[:cut], f"cut at byte {cut} of {len(data)}"
    elif kind == "zero":
        start, size = rng.randrange(len(data)), rng.randrange(1, 4097)
        out[start:start + size] = bytes(len(out[start:start + size]))
        what = f"bytes {start}-{min(start + size, len(data))} zeroed"
    elif kind == "append":
        extra = rng.randbytes(rng.randrange(1, 2001))
        return data + extra, f"{len(extra)} random bytes appended"
    else:
        what = flip(rng.randrange(len(data)))
    return bytes(out), what


def call(argv: list[str]) -> tuple[int, str, str, float]:
    """``activeclass ARGV`` in this process: exit status, stdout, stderr, seconds."""
    from activeclass_ros.cli import main

    out, err = io.StringIO(), io.StringIO()
    started = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main(argv)
        except BaseException as escaped:  # noqa: BLE001 - what the entry point let through is the finding
            status = -1
            err.write(f"escaped main: {type(escaped).__name__}: {escaped}\n")
    return status, out.getvalue(), err.getvalue(), time.perf_counter() - started


def judge(tool: str, status: int, out: str, err: str, complete: dict[str, int]) -> str:
    """What is wrong with an answer ("" for a clear one)."""
    if status not in (0, 1, 2):
        return f"exit status {status}: {err.strip()[:300]}"
    if "Traceback" in err or "internal error" in err:
        return f"internal error: {err.strip()[:300]}"
    if not (out.strip() or err.strip()):
        return "no output at all"
    if status == 2:
        lines = err.strip().splitlines()
        return "" if lines and ": error: " in lines[-1] else f"exit 2 without an error line: {err.strip()[:300]}"
    if status == 1 and "lost" not in out + err:
        return "exit 1 (data lost) without saying what was lost"
    if status == 0:  # nothing lost: every message was there
        if tool == "verify" and not out.split(": ", 1)[1].startswith(f"{complete['messages']} messages"):
            return f"exit 0 but: {out.splitlines()[0]}"
        if tool == "recover" and f": {complete['messages']} messages recovered" not in out:
            return f"exit 0 but: {out.splitlines()[0]}"
        if tool == "view" and f": {complete['messages']} messages of" not in out:
            return f"exit 0 but: {out.splitlines()[0]}"
        if tool == "replay" and json.loads(out)["actions"] != complete["observations"]:
            return f"exit 0 but {json.loads(out)['actions']} of {complete['observations']} observations replayed"
    return ""


def arguments(tool: str, bag: Path, work: Path) -> list[str]:
    return {"info": ["bag", "info", str(bag)], "verify": ["bag", "info", "--verify", str(bag)],
            "recover": ["bag", "recover", str(bag), "-o", str(work / "recovered.mcap")],
            "replay": ["replay", str(bag), "--json"],
            "view": ["view", str(bag), "--rrd", str(work / "view.rrd")]}[tool]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=200)
    p.add_argument("--seed", type=int, default=23)
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="bag-fuzz-") as folder:
        folder = Path(folder)
        intact = folder / "sample.mcap"
        complete = sample_bag(intact)
        data = intact.read_bytes()
        for tool in TOOLS:  # the intact sample: every tool answers 0 (and the imports and compilation are done)
            work = folder / "warm"
            work.mkdir()
            status, out, err, seconds = call(arguments(tool, intact, work))
            problem = judge(tool, status, out, err, complete) or ("" if status == 0 else f"exit {status}: {err.strip()}")
            print(json.dumps({"case": -1, "what": "intact", "tool": tool, "status": status, "seconds": seconds,
                              "problem": problem}), flush=True)
            shutil.rmtree(work)
        for case in range(args.cases):
            rng = random.Random(args.seed * 100_003 + case)
            kind = KINDS[case % len(KINDS)]
            bad, what = corrupt(data, kind, rng)
            bag = folder / f"case{case}.mcap"
            bag.write_bytes(bad)
            for tool in TOOLS:
                work = folder / f"case{case}-{tool}"
                work.mkdir()
                print(json.dumps({"case": case, "start": tool}), flush=True)  # the caller times each call
                status, out, err, seconds = call(arguments(tool, bag, work))
                print(json.dumps({"case": case, "kind": kind, "what": what, "tool": tool, "status": status,
                                  "seconds": seconds, "problem": judge(tool, status, out, err, complete),
                                  "answer": ((err.strip() or out.strip()).splitlines() or [""])[-1][:200]}), flush=True)
                shutil.rmtree(work)
            bag.unlink()


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    main()

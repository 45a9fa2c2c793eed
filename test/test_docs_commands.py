"""Every shell command of the documentation runs, so a renamed flag or subcommand fails CI.

The commands are the lines of the ```bash blocks of README.md, docs/*.md and
benchmarks/README.md (backslash continuations joined, ``#`` comments dropped, ``a && b`` run
as two commands).  Each document's commands run in order in one temporary directory, so a
bag that one command records is there for the next; ``config``, ``bags``, ``benchmarks``,
``launch`` and ``.venv`` are links to the checkout and the venv, and ``activeclass`` and the
node executables are the venv's (its ``bin`` leads ``PATH``).  Every ROS command runs on a
random ``ROS_DOMAIN_ID`` with discovery limited to this host, and without a display (so
``activeclass view`` writes a file instead of opening the viewer).

Cheap flags (:data:`CHEAP_FLAGS`): a command that the table names gets the table's flags
appended; argparse keeps the last value of a flag (``-K 20 --episodes 1`` runs one episode),
so the documented flags are still parsed, only with a cheaper value.  A command must exit
with status 0.

Not run (:data:`NOT_RUN`, each with its reason): then at least its flags are checked against
the program's ``--help``, its ``-p name:=value`` ROS parameters against the node's parameter
list, a ``ros2 launch`` argument against the launch file's declarations, a ``ros2 service
call`` against the service name and request fields, and a ``make`` target with ``make -n``.

```console blocks are transcripts: every ``$ command`` line runs (no cheap flags) and the
lines after it, up to the next ``$``, must be exactly its output (stdout, then stderr).
"""

from __future__ import annotations

import os
import random
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DOCUMENTS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md")), REPO / "benchmarks" / "README.md"]
#: Checkout entries the documented commands read, linked into each document's directory.
LINKED = ("config", "bags", "benchmarks", "launch")
#: Seconds one documented command may take (with its cheap flags).
COMMAND_TIMEOUT = 180

#: Command (program and subcommand, as :func:`command_key` names it) -> flags appended to it.
CHEAP_FLAGS: dict[str, tuple[str, ...]] = {
    "activeclass demo": ("--episodes", "1"),
    "activeclass evaluate": ("--episodes", "4", "--samples", "50", "--jobs", "1"),
    "activeclass solve": ("--samples", "50"),
    "activeclass experiment": ("--quick", "--out", "{tmp}/results", "--force"),  # not over docs/results
    "benchmarks/bench_exact.py": ("--repeat", "1", "--horizons", "2"),
    "benchmarks/bench_domains.py": ("--quick",),
    "benchmarks/bench_scaleout.py": ("--sizes", "10", "--horizons", "3", "--seeds", "2", "--samples", "20"),
    "benchmarks/bench_startup.py": ("--repeat", "1", "--skip-batch"),
    "benchmarks/bench_online.py": ("--targets", "1", "--episodes", "1", "--ids", "200"),
    "benchmarks/bench_signing.py": ("--targets", "1", "--episodes", "1", "--rounds", "1", "--repeat", "20"),
    "benchmarks/bench_wildlife_targets.py": ("--seeds", "1", "--jobs", "1"),
    "benchmarks/bench_view.py": ("--sizes", "2000"),  # the last --sizes wins
    "activeclass_ros.nodes.bag_player_node": ("--wait-for-subscribers", "0", "--delay", "0"),
    "benchmarks/bench_player.py": ("--messages", "2000", "--rate-messages", "1000"),
}

#: Commands that are not run -> why.  Their flags are still checked (module docstring).
NOT_RUN: dict[str, str] = {
    "make": "bootstraps .venv, then runs the demo or the whole test suite itself",
    "ros2": "needs a ROS 2 install (the ros2 command line)",
    "activeclass-simulator": "a node: it spins until interrupted (test_nodes.py runs it)",
    "activeclass-classifier": "a node: it spins until interrupted (test_nodes.py runs it)",
    "activeclass_ros.nodes.recorder_node": "a node: it spins until interrupted (test_recorder.py runs it)",
    "activeclass_ros.nodes.example_tracker": "a node: it publishes until interrupted (test_field_nodes.py runs it)",
    "activeclass view --screenshot": "renders through a Vulkan driver (a GPU or Mesa lavapipe; test_view.py)",
    "activeclass evaluate --scheduler": "needs a running Dask scheduler (test_scaleout.py starts one)",
    "dask": "a Dask scheduler or worker: it serves until stopped (test_scaleout.py runs them)",
    "benchmarks/bench_planners.py": "POMCP's closed loop takes minutes even with --quick",
    "benchmarks/bench_recording.py": "demo rounds with and without a recorder, and large bags: minutes",
}


@dataclass(frozen=True)
class Command:
    document: Path
    line: int
    argv: tuple[str, ...]
    output: tuple[str, ...] | None = None  # a transcript's documented output

    def where(self) -> str:
        return f"{_shown(self.document)}:{self.line}: {shlex.join(self.argv)}"


def _shown(path: Path) -> str:
    return str(path.relative_to(REPO)) if path.is_relative_to(REPO) else str(path)


def _logical_lines(block: str, first_line: int):
    """(line number, text) of a code block, backslash continuations joined."""
    pending, start = "", first_line
    for offset, raw in enumerate(block.splitlines()):
        if not pending:
            start = first_line + offset
        if raw.endswith("\\"):
            pending += raw[:-1] + " "
            continue
        yield start, pending + raw
        pending = ""


def _blocks(path: Path, language: str):
    """(first line number, body) of every ```language block of a Markdown file."""
    text = path.read_text()
    for match in re.finditer(rf"^```{language}\n(.*?)^```", text, re.M | re.S):
        yield text.count("\n", 0, match.start(1)) + 1, match.group(1)


def _split(path: Path, line: int, text: str) -> list[tuple[str, ...]]:
    tokens = shlex.split(text, comments=True)
    for token in tokens:
        if token in ("|", ";", ">", "<", "&", "||") or token.startswith((">", "2>")):
            raise AssertionError(f"{_shown(path)}:{line}: shell syntax {token!r} is not supported here")
    commands, current = [], []
    for token in tokens:
        if token == "&&":
            commands.append(tuple(current))
            current = []
        else:
            current.append(token)
    return [c for c in (*commands, tuple(current)) if c]


def documented_commands(path: Path) -> list[Command]:
    """The commands of the ```bash blocks of ``path``, in order."""
    return [Command(path, line, argv)
            for first, block in _blocks(path, "bash")
            for line, text in _logical_lines(block, first)
            for argv in _split(path, line, text)]


def transcripts(path: Path) -> list[Command]:
    """The ``$ command`` lines of the ```console blocks of ``path`` with their documented output."""
    found = []
    for first, block in _blocks(path, "console"):
        lines = block.splitlines()
        for i, text in enumerate(lines):
            if text.startswith("$ "):
                output = []
                for following in lines[i + 1:]:
                    if following.startswith("$ "):
                        break
                    output.append(following)
                argv = tuple(shlex.split(text[2:]))
                found.append(Command(path, first + i, argv, tuple(output)))
    return found


def command_key(argv: tuple[str, ...]) -> str:
    """What the tables are keyed by: ``activeclass SUB``, a script path, a module or a program."""
    program = Path(argv[0]).name
    if program == "activeclass":
        sub = argv[1] if len(argv) > 1 else ""
        for flag in ("--screenshot", "--scheduler"):  # commands whose flag needs more than this test has
            if flag in argv and f"activeclass {sub} {flag}" in NOT_RUN:
                return f"activeclass {sub} {flag}"
        return f"activeclass {sub}"
    if program.startswith("python"):
        return argv[2] if argv[1] == "-m" else argv[1]
    return program


def _environment(tmp: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(PATH=f"{BIN}{os.pathsep}{env.get('PATH', '')}", ROS_DOMAIN_ID=str(random.randint(1, 101)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return env


def _workdir(tmp: Path) -> Path:
    for name in LINKED:
        (tmp / name).symlink_to(REPO / name)
    (tmp / ".venv").symlink_to(Path(sys.prefix))
    return tmp


def _resolved(argv: tuple[str, ...]) -> list[str]:
    """The venv's interpreter for ``python``; everything else is found on the test's PATH."""
    return [sys.executable, *argv[1:]] if Path(argv[0]).name.startswith("python") else list(argv)


def _run(argv: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=COMMAND_TIMEOUT,
                          stdin=subprocess.DEVNULL)


ALL_COMMANDS = [c for path in DOCUMENTS for c in documented_commands(path)]
RUN_DOCUMENTS = [p for p in DOCUMENTS if any(command_key(c.argv) not in NOT_RUN for c in documented_commands(p))]


@pytest.mark.slow
@pytest.mark.parametrize("path", RUN_DOCUMENTS, ids=_shown)
def test_documented_commands_run(path, tmp_path):
    cwd, env = _workdir(tmp_path), _environment(tmp_path)
    for command in documented_commands(path):
        key = command_key(command.argv)
        if key in NOT_RUN:
            continue
        extra = [flag.format(tmp=tmp_path) for flag in CHEAP_FLAGS.get(key, ())]
        if key == "activeclass demo":
            extra += ["--domain-id", env["ROS_DOMAIN_ID"]]
        result = _run(_resolved(command.argv) + extra, cwd, env)
        assert result.returncode == 0, (f"{command.where()} (run with {shlex.join(extra)}) exited with "
                                        f"{result.returncode}:\n{result.stdout[-2000:]}{result.stderr[-2000:]}")


@pytest.mark.parametrize("command", [c for path in DOCUMENTS for c in transcripts(path)], ids=Command.where)
def test_documented_transcripts_are_the_output(command, tmp_path):
    result = _run(_resolved(command.argv), _workdir(tmp_path), _environment(tmp_path))
    actual = (result.stdout + result.stderr).rstrip("\n").splitlines()
    assert [line.rstrip() for line in actual] == [line.rstrip() for line in command.output], command.where()


def _program_length(argv: tuple[str, ...]) -> int:
    """How many leading words name the program: ``activeclass bag info``, ``python -m module``..."""
    if Path(argv[0]).name == "activeclass":
        return 3 if argv[1] == "bag" else 2
    if Path(argv[0]).name == "dask":  # dask scheduler, dask worker
        return 2
    if Path(argv[0]).name.startswith("python"):
        return 3 if argv[1] == "-m" else 2
    return 1


def _help_text(argv: tuple[str, ...], env: dict[str, str], cwd: Path) -> str:
    head = argv[:_program_length(argv)]
    result = _run(_resolved(head) + ["--help"], cwd, env)
    assert result.returncode == 0, f"{shlex.join(head)} --help failed:\n{result.stderr}"
    return result.stdout


def _options(help_text: str) -> set[str]:
    """The option strings argparse lists in a help text (``  --samples SAMPLES, -N SAMPLES  ...``)."""
    options = set()
    for line in help_text.splitlines():
        listed = re.match(r"^ {2,}(-.*?)(?: {2,}|$)", line)
        if listed:
            options |= set(re.findall(r"(?<![\w-])(--?\w[\w-]*)", listed.group(1)))
    return options


def _check_flags(command: Command, help_text: str) -> None:
    argv = list(command.argv)
    own = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    options = _options(help_text)
    for token in own[_program_length(command.argv):]:
        flag = token.split("=", 1)[0]
        if flag.startswith("-") and not re.fullmatch(r"-[\d.]+", flag):
            assert flag in options, f"{command.where()}: {flag} is not an option of the program ({sorted(options)})"
    if "--ros-args" in argv:
        ros = argv[argv.index("--ros-args") + 1:]
        for option, value in zip(ros, ros[1:]):
            if option == "-p":
                name = value.split(":=", 1)[0]
                assert re.search(rf"^  {re.escape(name)} \(default", help_text, re.M), \
                    f"{command.where()}: the node has no parameter {name}"
            elif option == "--params-file":
                assert (REPO / value).is_file(), f"{command.where()}: no file {value}"


def _launch_arguments(path: Path) -> list[str]:
    """The names in the launch file's ``ARGUMENTS`` table of ``(name, default, description)``."""
    import ast

    tree = ast.parse(path.read_text())
    table = next(node.value for node in tree.body if isinstance(node, ast.Assign)
                 and any(getattr(t, "id", "") == "ARGUMENTS" for t in node.targets))
    return [name for name, _, _ in ast.literal_eval(table)]


def _node_parameters(name: str, command: Command) -> tuple[str, dict]:
    """The node a ``ros2`` command names (``/classifier``, ``/r2/simulator``) and its parameter specs."""
    from activeclass_ros.nodes.classifier_params import CLASSIFIER_SPECS
    from activeclass_ros.nodes.lifecycle import LIFECYCLE_SPECS
    from activeclass_ros.nodes.simulator_node import SIMULATOR_SPECS

    node = name.rsplit("/", 1)[-1]
    specs = {"classifier": CLASSIFIER_SPECS, "simulator": SIMULATOR_SPECS}
    assert node in specs, f"{command.where()}: no node {name}"
    return node, {spec.name: spec for spec in specs[node] + LIFECYCLE_SPECS}


def _check_ros2(command: Command) -> None:
    argv = command.argv
    if argv[1] == "launch":
        package, launch_file = argv[2], argv[3]
        assert package == "activeclass_ros", command.where()
        declared = set(_launch_arguments(REPO / "launch" / launch_file))
        for argument in argv[4:]:
            assert argument.split(":=", 1)[0] in declared, f"{command.where()}: not a launch argument ({declared})"
    elif argv[1:3] in (("param", "set"), ("param", "dump")):
        node, parameters = _node_parameters(argv[3], command)
        if argv[2] == "set":
            assert argv[4] in parameters and parameters[argv[4]].dynamic, \
                f"{command.where()}: {argv[4]} is not a dynamic parameter of {node}"
    elif argv[1:3] == ("lifecycle", "set"):
        _node_parameters(argv[3], command)
        assert argv[4] in ("configure", "activate", "deactivate", "cleanup", "shutdown"), command.where()
    elif argv[1:3] == ("topic", "echo"):
        from activeclass_ros.nodes.ros_interface import RECORDED_TOPICS
        assert argv[3] in {t.name if t.name.startswith("/") else "/" + t.name for t in RECORDED_TOPICS}, \
            f"{command.where()}: not a topic of the nodes"
    elif argv[1:3] == ("service", "call"):
        import yaml
        from activeclass_msgs import srv

        from activeclass_ros.online.interface import RESET_EPISODE_SERVICE
        name, service_type, request = argv[3:6]
        assert name.endswith("/" + RESET_EPISODE_SERVICE), command.where()  # in any namespace
        package, _, type_name = service_type.split("/")
        assert package == "activeclass_msgs", command.where()
        fields = getattr(srv, type_name).Request.get_fields_and_field_types()
        assert set(yaml.safe_load(request)) <= set(fields), f"{command.where()}: request fields are {list(fields)}"
    else:
        raise AssertionError(f"{command.where()}: no check for this ros2 command")


@pytest.mark.parametrize("command", [c for c in ALL_COMMANDS if command_key(c.argv) in NOT_RUN], ids=Command.where)
def test_commands_not_run_still_parse(command, tmp_path):
    key = command_key(command.argv)
    if key == "make":
        result = subprocess.run(["make", "-n", *command.argv[1:]], cwd=REPO, capture_output=True, text=True,
                                timeout=60)
        assert result.returncode == 0, f"{command.where()}: {result.stderr}"
    elif key == "ros2":
        _check_ros2(command)
    else:
        _check_flags(command, _help_text(command.argv, _environment(tmp_path), _workdir(tmp_path)))


def test_every_table_entry_is_a_documented_command():
    """The tables hold no stale entries, and every document with commands is found."""
    keys = {command_key(c.argv) for c in ALL_COMMANDS}
    assert set(CHEAP_FLAGS) <= keys, f"cheap flags for undocumented commands: {set(CHEAP_FLAGS) - keys}"
    assert set(NOT_RUN) <= keys, f"skip entries for undocumented commands: {set(NOT_RUN) - keys}"
    assert {c.document.name for c in ALL_COMMANDS} >= {"README.md", "ros.md", "recording.md", "REPRODUCTION.md"}


def test_extraction_joins_continuations_splits_chains_and_drops_comments(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("text\n```bash\nactiveclass solve a \\\n    --json   # a comment\n"
                    "activeclass export b --out b.yaml && activeclass solve b.yaml\n```\n"
                    "```console\n$ activeclass solve x\nan answer\n```\n")
    commands = documented_commands(page)
    assert [(c.line, c.argv) for c in commands] == [
        (3, ("activeclass", "solve", "a", "--json")), (5, ("activeclass", "export", "b", "--out", "b.yaml")),
        (5, ("activeclass", "solve", "b.yaml"))]
    [transcript] = transcripts(page)
    assert transcript.argv == ("activeclass", "solve", "x") and transcript.output == ("an answer",)

"""Output files that never destroy data: the rule every command that writes a file follows.

* an output that resolves (symlinks, ``..``, hard links) to one of the inputs is refused;
* an existing output is refused unless ``force`` (``--force``);
* the output is written to a temporary file (or directory) beside it and renamed into place
  only when the writing succeeded; on failure the temporary is removed, so nothing is left
  behind and an existing file is unchanged.

Use :func:`safe_output` as a context manager around the code that writes the file::

    with safe_output(args.output, inputs=[args.bag], force=args.force) as temporary:
        write_everything(temporary)
"""

from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterable, Iterator


class OutputError(ValueError):
    """An output that would destroy data (printed as one line by the CLI)."""


def _same(a: Path, b: Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_output(output: str | Path, *, inputs: Iterable[str | Path] = (), force: bool = False) -> Path:
    """``output`` as a Path; :class:`OutputError` if it is an input, or exists and ``force`` is False."""
    output = Path(output)
    for source in map(Path, inputs):
        inside = list(source.iterdir()) if source.is_dir() else []
        if _same(output, source) or any(_same(output, s) for s in inside) or \
                source.resolve().is_relative_to(output.resolve()):
            raise OutputError(f"{output}: is (or holds) the input {source}; writing it would destroy the input")
    if (output.exists() or output.is_symlink()) and not force:
        raise OutputError(f"{output}: exists; give --force to replace it")
    if output.is_dir() and not output.is_symlink() and force and any(True for _ in output.iterdir()) \
            and not _looks_replaceable(output):
        raise OutputError(f"{output}: a non-empty directory that is not a bag; not replacing it even with --force")
    if not output.parent.is_dir():
        raise OutputError(f"{output}: its directory {output.parent} does not exist")
    return output


def _looks_replaceable(directory: Path) -> bool:
    """A directory --force may replace: a rosbag2 directory (metadata.yaml and .mcap files only)."""
    return all(p.is_file() and (p.suffix == ".mcap" or p.name == "metadata.yaml") for p in directory.iterdir())


@contextmanager
def safe_output(output: str | Path, *, inputs: Iterable[str | Path] = (), force: bool = False,
                directory: bool = False) -> Iterator[Path]:
    """A temporary path beside ``output`` (a file, or with ``directory`` an empty directory) that
    replaces ``output`` when the block succeeds; checked first with :func:`check_output`."""
    output = check_output(output, inputs=inputs, force=force)
    prefix = f".{output.name}."
    if directory:
        temporary = Path(tempfile.mkdtemp(prefix=prefix, suffix=".tmp", dir=output.parent))
        temporary.chmod(0o777 & ~_umask())
    else:
        handle, name = tempfile.mkstemp(prefix=prefix, suffix=".tmp" + output.suffix, dir=output.parent)
        os.close(handle)
        temporary = Path(name)
        temporary.chmod(0o666 & ~_umask())  # the mode a plain open() would have given
    try:
        yield temporary
        replace_output(temporary, output)
    except BaseException:
        _remove(temporary)
        raise


#: What a long-running writer (the recorder) adds to its output's name until it finishes.
PARTIAL_SUFFIX = ".partial"


def partial_path(output: str | Path) -> Path:
    """Where a long-running writer (the recorder) writes until it finishes: ``NAME.partial`` beside
    ``NAME``; after a crash that is the file to recover."""
    output = Path(output)
    return output.with_name(f"{output.name}{PARTIAL_SUFFIX}")


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def replace_output(temporary: Path, output: Path) -> None:
    """Move a finished ``temporary`` (file or directory) onto ``output`` (replacing it)."""
    if temporary.is_dir() and output.is_dir() and not output.is_symlink():
        old = output.with_name(f".{output.name}.old")
        os.replace(output, old)
        os.replace(temporary, output)
        shutil.rmtree(old)
    else:
        os.replace(temporary, output)


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)

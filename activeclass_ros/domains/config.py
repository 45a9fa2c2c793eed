"""Scenario configurations: ``config/scenarios/<name>.yaml`` plus ``--set key=value`` overrides.

A scenario file is a flat-ish YAML mapping; nested mappings (``costs``, ``thresholds``,
``prior``) are overridden with dotted keys (``--set costs.alarm=2``).  Only keys present in
the file may be set, so a typo is one clear error line.  Every key is documented in
``docs/scenarios.md``.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import yaml

from ..core.model import ModelError
from ..core.model_file import SAFE_LOADER


def read_scenario_file(path: Path) -> dict[str, Any]:
    """The YAML mapping of a scenario file."""
    try:
        data = yaml.load(path.read_text(), Loader=SAFE_LOADER)
    except OSError as err:
        raise ModelError(f"{path}: cannot read ({err.strerror or err})") from None
    except yaml.YAMLError as err:
        raise ModelError(f"{path}: not valid YAML: {getattr(err, 'problem', err)}") from None
    if not isinstance(data, dict):
        raise ModelError(f"{path}: the top level must be a mapping")
    return data


def apply_overrides(config: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``config`` with ``{"a.b": value}`` overrides applied to existing keys only."""
    out = copy.deepcopy(config)
    for key, value in overrides.items():
        parts = key.split(".")
        node = out
        for depth, part in enumerate(parts):
            if not isinstance(node, dict) or part not in node:
                prefix = ".".join(parts[:depth])
                choices = sorted(node) if isinstance(node, dict) else []
                raise ModelError(f"--set {key}: unknown key"
                                 + (f" under {prefix!r}" if prefix else "")
                                 + (f" (allowed: {', '.join(_dotted(node, prefix))})" if choices else ""))
            if depth == len(parts) - 1:
                if isinstance(node[part], dict) and not isinstance(value, dict):
                    raise ModelError(f"--set {key}: is a group; set one of {', '.join(_dotted(node[part], key))}")
                node[part] = value
            else:
                node = node[part]
    return out


def _dotted(mapping: dict, prefix: str) -> list[str]:
    """Every settable key of ``mapping`` in dotted form."""
    keys = []
    for k, v in mapping.items():
        name = f"{prefix}.{k}" if prefix else str(k)
        keys.extend(_dotted(v, name) if isinstance(v, dict) else [name])
    return keys


class ConfigReader:
    """Typed access to a scenario mapping; every failure names the key in one line."""

    def __init__(self, config: dict[str, Any], name: str):
        self.config = config
        self.name = name

    def raw(self, key: str) -> Any:
        node: Any = self.config
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                raise ModelError(f"{self.name}.{key}: missing")
            node = node[part]
        return node

    def fail(self, key: str, message: str) -> ModelError:
        return ModelError(f"{self.name}.{key}: {message}")

    def number(self, key: str, low: float = -math.inf, high: float = math.inf) -> float:
        value = self.raw(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(key, f"{value!r} is not a finite number")
        if not low <= value <= high:
            raise self.fail(key, f"{value!r} is outside [{low:g}, {high:g}]")
        return float(value)

    def integer(self, key: str, low: int = 0, high: int | None = None) -> int:
        value = self.raw(key)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, f"{value!r} is not an integer")
        if value < low or (high is not None and value > high):
            raise self.fail(key, f"{value!r} is outside [{low}, {high if high is not None else 'inf'}]")
        return value

    def threshold(self, key: str) -> float:
        """A classification threshold ``lambda`` in ``(0.5, 1]`` (eq. (4))."""
        value = self.number(key, 0.5, 1.0)
        if value <= 0.5:
            raise self.fail(key, f"{value!r} is outside (0.5, 1]")
        return value

    def optional_number(self, key: str, low: float = 0.0) -> float:
        """A number, or ``null`` for infinity (the cost bound)."""
        return math.inf if self.raw(key) is None else self.number(key, low)

    def mapping(self, key: str, keys: tuple[str, ...]) -> dict[str, Any]:
        value = self.raw(key)
        if not isinstance(value, dict) or set(map(str, value)) != set(keys):
            raise self.fail(key, f"must map exactly {', '.join(keys)}")
        return {str(k): v for k, v in value.items()}

    def check_keys(self, allowed: set[str]) -> None:
        unknown = sorted(str(k) for k in self.config if k not in allowed)
        if unknown:
            raise self.fail(unknown[0], f"unknown key (allowed: {', '.join(sorted(allowed))})")

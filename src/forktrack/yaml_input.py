"""YAML input shared by every user file (scenarios, locator configurations): strict parsing and
pydantic error locations in the ``a.b[2].c`` form used by every ``file: field: reason`` message.

:func:`read_yaml` uses PyYAML's safe loader and rejects a mapping that repeats a key (PyYAML would
keep the last one silently).
"""

from __future__ import annotations

from pathlib import Path

import yaml

from .errors import ForktrackError, ScenarioError


class UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that rejects a mapping with a repeated key (PyYAML keeps the last silently)."""


def _construct_mapping(loader: UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def read_yaml(path: Path, error: type[ForktrackError] = ScenarioError) -> object:
    """Parse a YAML file (unique keys enforced); unreadable or malformed files raise ``error``."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"cannot read file ({exc.strerror or exc})", file=path) from None
    except UnicodeDecodeError:
        raise error("not a UTF-8 text file", file=path) from None
    try:
        return yaml.load(text, Loader=UniqueKeyLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "yaml"
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise error(f"invalid YAML: {problem}", file=path, field=where) from None


def format_loc(loc: tuple) -> str:
    """Pydantic error location → ``building.walls[2].thickness_m``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("function-after", "function-before") or str(part).startswith("function-"):
            continue
        else:
            out += ("." if out else "") + str(part)
    return out or "<root>"

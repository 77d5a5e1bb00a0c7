"""Configuration loading and validation with errors that name the offending key.

The schema lives in ``workflow/schemas/config.schema.yaml``; a property whose value is
``{"$ref": "sections/<stage>.schema.yaml"}`` is replaced by the YAML file of that name
(relative to the main schema), so each stage owns its section of the schema.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import jsonschema
import yaml

from carfuse.errors import CarfuseError

__all__ = ["ConfigError", "load_schema", "validate_config", "load_config"]


class ConfigError(CarfuseError):
    """The configuration breaks the schema; the message names the key."""


def _inline_refs(node: Any, base: Path) -> Any:
    if isinstance(node, dict):
        ref = node.get("$ref")
        if isinstance(ref, str) and not ref.startswith("#") and len(node) == 1:
            sub = yaml.safe_load((base / ref).read_text(encoding="utf-8"))
            if isinstance(sub, dict):
                # An embedded resource of its own, so the section's internal
                # "#/$defs/..." references resolve within the section file.
                sub.setdefault("$id", f"urn:carfuse:schema:{Path(ref).stem}")
            return _inline_refs(sub, (base / ref).parent)
        return {k: _inline_refs(v, base) for k, v in node.items()}
    if isinstance(node, list):
        return [_inline_refs(v, base) for v in node]
    return node


def load_schema(path: str | os.PathLike) -> dict:
    """Load the main schema with its per-stage section files inlined."""
    path = Path(path)
    return _inline_refs(yaml.safe_load(path.read_text(encoding="utf-8")), path.parent)


def _key_path(err: jsonschema.ValidationError) -> str:
    parts = []
    for p in err.absolute_path:
        parts.append(f"[{p}]" if isinstance(p, int) else (("." if parts else "") + str(p)))
    return "".join(parts) or "<top level>"


def validate_config(config: dict, schema_path: str | os.PathLike, source: str = "config") -> dict:
    """Validate ``config`` (filling schema defaults is *not* done: the file is explicit).

    Raises
    ------
    ConfigError
        Listing every violation as ``<source>: key 'a.b.c': <what was expected>``.
    """
    schema = load_schema(schema_path)
    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(validator.iter_errors(config), key=lambda e: list(map(str, e.absolute_path)))
    if errors:
        lines = []
        for e in errors:
            key = _key_path(e)
            if e.validator == "additionalProperties":
                allowed = sorted(e.schema.get("properties", {}))
                lines.append(f"{source}: key '{key}': {e.message}; allowed keys: {allowed}")
            else:
                lines.append(f"{source}: key '{key}': {e.message}")
        raise ConfigError("invalid configuration:\n  " + "\n  ".join(lines))
    return config


def load_config(config_path: str | os.PathLike, schema_path: str | os.PathLike) -> dict:
    """Read a YAML config file and validate it."""
    config_path = Path(config_path)
    try:
        config = yaml.safe_load(config_path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ConfigError(f"{config_path}: not valid YAML: {exc}") from exc
    if not isinstance(config, dict):
        raise ConfigError(f"{config_path}: expected a mapping at top level")
    return validate_config(config, schema_path, source=str(config_path))

"""Configuration loading and validation with errors that name the offending key.

The schema lives in ``workflow/schemas/config.schema.yaml``; a property whose value is
``{"$ref": "sections/<stage>.schema.yaml"}`` is replaced by the YAML file of that name
(relative to the main schema), so each stage owns its section of the schema.

Three checks beyond the JSON schema's own keywords, all before any job runs:

* every ``number`` is finite: the validator's type checker refuses NaN and
  +-infinity wherever the schema asks for a number (and :func:`nonfinite_keys`
  catches them in the free-form sections the schema leaves to the library);
* the sizes the config implies (samples per scenario, Monte-Carlo runs x samples,
  the memory that takes) are checked against the section ``limits`` (:func:`check_sizes`);
* YAML is read by :class:`ConfigLoader`, which resolves numbers as YAML 1.2 does
  (``1.0e12``, ``1e-3`` are floats; PyYAML's 1.1 rules read them as strings) and
  whose syntax errors name the file, line and column (:func:`load_yaml`).

Examples
--------
>>> from carfuse.config import load_yaml_text
>>> load_yaml_text("duration_s: 1.0e12\\nstep: 1e-3\\n")
{'duration_s': 1000000000000.0, 'step': 0.001}
"""

from __future__ import annotations

import copy
import functools
import json
import math
import numbers
import os
import re
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import jsonschema
import yaml

from carfuse.errors import CarfuseError

__all__ = [
    "ConfigError",
    "ConfigLoader",
    "MC_BYTES_PER_RUN_SAMPLE",
    "SIM_BYTES_PER_SAMPLE",
    "check_sizes",
    "load_config",
    "load_schema",
    "load_yaml",
    "load_yaml_text",
    "merge_config",
    "workflow_config",
    "nonfinite_keys",
    "validate_config",
]


class ConfigError(CarfuseError):
    """The configuration breaks the schema; the message names the key."""


class ConfigLoader(yaml.SafeLoader):
    """PyYAML's safe loader with the YAML 1.2 float rule.

    YAML 1.1 (PyYAML) takes a float only with a dot and a signed exponent, so
    ``1.0e12`` and ``1e-3`` would be strings and refused as "not of type number".
    The YAML 1.2 core-schema pattern below accepts them; ``.nan``/``.inf`` stay floats
    (and are refused by the validation, naming the key).
    """


# YAML 1.2 core schema float (plus YAML 1.1's underscores and special values).
_FLOAT_RE = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)
ConfigLoader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag != "tag:yaml.org,2002:float"]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
ConfigLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_RE, list("-+0123456789."))


def load_yaml_text(text: str, source: str = "<string>") -> Any:
    """Parse YAML ``text`` with :class:`ConfigLoader`; a syntax error names line and column.

    Raises
    ------
    ConfigError
        ``<source>: line L, column C: not valid YAML: <problem>``.
    """
    try:
        return yaml.load(text, Loader=ConfigLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"{source}: {where}not valid YAML: {problem}") from None


def load_yaml(path: str | os.PathLike) -> Any:
    """Read a YAML file with :func:`load_yaml_text`; a missing file is a :class:`ConfigError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot be read as UTF-8 text ({exc})") from None
    return load_yaml_text(text, str(path))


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
    """Load the main schema with its per-stage section files inlined (a fresh copy)."""
    path = Path(path).resolve()
    stamp = tuple(p.stat().st_mtime_ns for p in [path, *sorted(path.parent.rglob("*.yaml"))])
    return copy.deepcopy(_load_schema(path, stamp))


@functools.lru_cache(maxsize=8)
def _load_schema(path: Path, stamp: tuple) -> dict:
    # cached per file version (``stamp``: the modification times of the schema files)
    return _inline_refs(yaml.safe_load(path.read_text(encoding="utf-8")), path.parent)


def _key_path(err: jsonschema.ValidationError) -> str:
    parts = list(err.absolute_path)
    if err.validator == "required" and "'" in err.message:
        parts.append(err.message.split("'")[1])  # name the missing key itself
    return _join(parts)


def _join(parts: list) -> str:
    out = []
    for p in parts:
        out.append(f"[{p}]" if isinstance(p, int) else (("." if out else "") + str(p)))
    return "".join(out) or "<top level>"


def _finite_number(checker, instance) -> bool:
    # A JSON number is finite (RFC 8259); NaN and infinity are not numbers here.
    return (
        isinstance(instance, numbers.Real)
        and not isinstance(instance, bool)
        and math.isfinite(instance)
    )


_Validator = jsonschema.validators.extend(
    jsonschema.Draft202012Validator,
    type_checker=jsonschema.Draft202012Validator.TYPE_CHECKER.redefine("number", _finite_number),
)


@functools.lru_cache(maxsize=8)
def _validator(schema_json: str):
    # one compiled validator per schema version (building one is most of a check's time)
    return _Validator(json.loads(schema_json))


def nonfinite_keys(node: Any, path: tuple = ()) -> Iterator[str]:
    """Key paths (``a.b[2].c``) of every NaN or infinite float in a nested config."""
    if isinstance(node, float) and not math.isfinite(node):
        yield _join(list(path))
    elif isinstance(node, Mapping):
        for k, v in node.items():
            yield from nonfinite_keys(v, (*path, k))
    elif isinstance(node, list | tuple):
        for i, v in enumerate(node):
            yield from nonfinite_keys(v, (*path, i))


def _message(e: jsonschema.ValidationError) -> str:
    if e.validator == "additionalProperties":
        allowed = sorted(e.schema.get("properties", {}))
        return f"{e.message}; allowed keys: {allowed}"
    if e.validator == "required":
        return "missing; this key is required (config/config.yaml has every key with its default)"
    if e.validator == "type" and isinstance(e.instance, float) and not math.isfinite(e.instance):
        return f"{e.instance} is not a finite number (NaN and infinity are refused)"
    return e.message


def validate_config(config: dict, schema_path: str | os.PathLike, source: str = "config") -> dict:
    """Validate ``config`` (filling schema defaults is *not* done: the file is explicit).

    Raises
    ------
    ConfigError
        Listing every violation as ``<source>: key 'a.b.c': <what was expected>``.
    """
    if not isinstance(config, Mapping):
        raise ConfigError(f"{source}: expected a mapping of keys at top level")
    schema = load_schema(schema_path)
    validator = _validator(json.dumps(schema, sort_keys=True))
    errors = sorted(validator.iter_errors(config), key=lambda e: list(map(str, e.absolute_path)))
    lines = [f"{source}: key '{_key_path(e)}': {_message(e)}" for e in errors]
    seen = {_key_path(e) for e in errors}
    lines += [
        f"{source}: key '{k}': not a finite number (NaN and infinity are refused)"
        for k in nonfinite_keys(config)
        if k not in seen
    ]
    if lines:
        raise ConfigError("invalid configuration:\n  " + "\n  ".join(lines))
    check_sizes(config, schema, source)
    return config


#: Memory a simulated sample takes while a scenario is simulated and written [bytes].
#: Measured (peak RSS of ``run_simulate`` at two durations, this machine): the paper
#: scenario 3.7 kB per sample (417 -> 8333 samples: 193 -> 222 MB), the motor bench
#: 0.46 kB; the larger, rounded up, bounds every scenario.
SIM_BYTES_PER_SAMPLE = 4000
#: Memory one Monte-Carlo run takes per sample in the merge job [bytes]: 674 MB peak
#: for 1000 runs of 417 samples (benchmarks/bench_campaign.py, fusion.smk), so
#: ~1.6 kB per run and sample including the fixed part.
MC_BYTES_PER_RUN_SAMPLE = 1600
_INT64_MAX = 2**63 - 1


def _limits(config: Mapping[str, Any], schema: Mapping[str, Any]) -> dict[str, Any]:
    props = schema.get("properties", {}).get("limits", {}).get("properties", {})
    out = {k: v["default"] for k, v in props.items() if "default" in v}
    out.update(config.get("limits") or {})
    return out


def _evaluation_scenario(config: Mapping[str, Any]) -> str | None:
    ev = (config.get("logs") or {}).get("evaluation")
    m = re.fullmatch(r"results/simulate/([a-z][a-z0-9_]*)\.mcap", str(ev or ""))
    return m.group(1) if m and m.group(1) in config.get("scenarios", {}) else None


def _scenario_sizes(config: Mapping[str, Any], lim: Mapping[str, Any], source: str) -> list[str]:
    out = []
    mem_mb = float(lim["max_memory_mb"])
    for name, sc in config["scenarios"].items():
        key = f"scenarios.{name}"
        dur, dt = float(sc["duration_s"]), float(sc["sample_time_s"])
        n = dur / dt
        if not n >= 2:
            out.append(
                f"{source}: keys '{key}.duration_s' / '{key}.sample_time_s': {dur:g} s / "
                f"{dt:g} s = {n:.3g} samples; expected at least 2"
            )
        elif n > float(lim["max_samples"]):
            out.append(
                f"{source}: keys '{key}.duration_s' / '{key}.sample_time_s': {dur:g} s / "
                f"{dt:g} s = {n:.3g} samples; expected at most limits.max_samples = "
                f"{float(lim['max_samples']):.3g}"
            )
        elif n * SIM_BYTES_PER_SAMPLE / 1e6 > mem_mb:
            out.append(
                f"{source}: keys '{key}.duration_s' / '{key}.sample_time_s': {n:.3g} samples "
                f"need ~{n * SIM_BYTES_PER_SAMPLE / 1e6:.3g} MB to simulate; expected at most "
                f"limits.max_memory_mb = {mem_mb:g} MB"
            )
        end = int(config["start_time_ns"]) + dur * 1e9
        if end > _INT64_MAX:
            out.append(
                f"{source}: keys 'start_time_ns' + '{key}.duration_s': the last stamp "
                f"{end:.3g} ns overflows a ROS 2 stamp; expected at most {_INT64_MAX} ns"
            )
    return out


def _mc_sizes(config: Mapping[str, Any], lim: Mapping[str, Any], source: str) -> list[str]:
    mc = ((config.get("fusion") or {}).get("mc")) or {}
    if not mc:
        return []
    out = []
    runs, per = int(mc["n_runs"]), int(mc["runs_per_shard"])
    shards = -(-runs // per)
    if runs > int(lim["max_mc_runs"]):
        out.append(
            f"{source}: key 'fusion.mc.n_runs': {runs} runs; expected at most "
            f"limits.max_mc_runs = {int(lim['max_mc_runs'])}"
        )
    elif shards * len(mc["noise_scales"]) > int(lim["max_jobs"]):
        out.append(
            f"{source}: keys 'fusion.mc.n_runs' / 'fusion.mc.runs_per_shard' x "
            f"'fusion.mc.noise_scales': {shards} shards x {len(mc['noise_scales'])} levels "
            f"= {shards * len(mc['noise_scales'])} jobs; expected at most limits.max_jobs = "
            f"{int(lim['max_jobs'])}"
        )
    ev = _evaluation_scenario(config)
    if ev is not None and runs > 0:
        sc = config["scenarios"][ev]
        n = float(sc["duration_s"]) / float(sc["sample_time_s"])
        mb = runs * n * MC_BYTES_PER_RUN_SAMPLE / 1e6
        if mb > float(lim["max_memory_mb"]):
            out.append(
                f"{source}: keys 'fusion.mc.n_runs' x 'scenarios.{ev}' ({runs} runs x "
                f"{n:.3g} samples): the Monte-Carlo merge needs ~{mb:.3g} MB; expected at "
                f"most limits.max_memory_mb = {float(lim['max_memory_mb']):g} MB"
            )
    return out


def check_sizes(
    config: Mapping[str, Any], schema: Mapping[str, Any], source: str = "config"
) -> None:
    """Refuse a config whose implied sizes exceed the limits (section ``limits``).

    Samples per scenario (``duration_s / sample_time_s``, at least 2, at most
    ``limits.max_samples``, and their simulation memory at most
    ``limits.max_memory_mb``), the last stamp of a scenario within int64 nanoseconds,
    Monte-Carlo runs (``limits.max_mc_runs``), jobs (``limits.max_jobs``) and the merge
    job's memory (runs x samples of the evaluation scenario). Run on a config that
    passed the schema.

    Raises
    ------
    ConfigError
        Naming the keys whose product is too large and the limit.
    """
    lim = _limits(config, schema)
    lines = _scenario_sizes(config, lim, source) + _mc_sizes(config, lim, source)
    if lines:
        raise ConfigError("configuration too large or too small:\n  " + "\n  ".join(lines))


def merge_config(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """Merge like Snakemake 9's ``update_config``: mappings key by key, the rest replaced.

    Returns a new dict; neither argument is modified.

    Examples
    --------
    >>> merge_config({"a": {"b": 1, "c": [1]}}, {"a": {"c": [2]}})
    {'a': {'b': 1, 'c': [2]}}
    """
    out = copy.deepcopy(dict(base))
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge_config(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def workflow_config(
    default: str | os.PathLike,
    configfiles: list[str] = (),  # type: ignore[assignment]
    overrides: Mapping[str, Any] | None = None,
) -> dict:
    """The workflow's config: ``default``, then each of ``configfiles``, then ``overrides``.

    Called by the Snakefile with ``config/config.yaml`` beside it, Snakemake's
    ``--configfile`` paths and its ``--config`` mapping. Snakemake itself reads the
    ``--configfile`` files with PyYAML's YAML 1.1 rules (``1.0e12`` a string), so they
    are read again here with :class:`ConfigLoader`.

    Raises
    ------
    ConfigError
        A missing or unreadable file, a YAML syntax error (file, line, column), or a
        file whose top level is not a mapping.
    """
    config: dict = {}
    for path in [default, *configfiles]:
        doc = load_yaml(path)
        if doc is None:
            doc = {}
        if not isinstance(doc, Mapping):
            raise ConfigError(f"{path}: expected a mapping of keys at top level")
        config = merge_config(config, doc)
    return merge_config(config, overrides or {})


def load_config(config_path: str | os.PathLike, schema_path: str | os.PathLike) -> dict:
    """Read a YAML config file and validate it."""
    config = load_yaml(config_path)
    if not isinstance(config, dict):
        raise ConfigError(f"{config_path}: expected a mapping at top level")
    return validate_config(config, schema_path, source=str(config_path))

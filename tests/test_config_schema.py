"""The config schema against the library (issue 14 item 2) and its value checks (issue 19 item 1).

One source of truth: where the schema states a default, a range or a choice list for a
setting a library dataclass also defines, the two must agree; each test below fails on
a drift (the issue's examples: estimator ``ekf`` in the schema only,
``relinearise_passes`` >= 0 vs >= 1, ``obs_window`` >= 2 vs >= 1, NoiseOptions
defaults written twice, fallback noise keys known only to ``SensorNoise.from_dict``).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re

import pytest

from carfuse.config import (
    ConfigError,
    check_sizes,
    load_schema,
    load_yaml,
    load_yaml_text,
    nonfinite_keys,
    validate_config,
    workflow_config,
)


@pytest.fixture(scope="module")
def schema(schema_path):
    return load_schema(schema_path)


def _defaults(cls) -> dict:
    out = {}
    for f in dataclasses.fields(cls):
        if f.name.startswith("_"):
            continue
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


def _norm(v):
    return list(v) if isinstance(v, tuple) else v


def _section(schema, *path):
    node = schema
    for p in path:
        node = node["properties"][p]
    return node["properties"]


# ------------------------------------------------------------------ schema == library


def test_log_policy_schema_is_clean_policy(schema):
    from carfuse.logs.timebase import CleanPolicy

    props = _section(schema, "log_policy")
    lib = _defaults(CleanPolicy)
    assert set(props) == set(lib)
    for k, v in lib.items():
        assert props[k]["default"] == v, k
    for k, allowed in CleanPolicy._CHOICES.items():
        assert set(props[k]["enum"]) == set(allowed), k


def test_noise_options_schema_is_noise_options(schema, default_config):
    from carfuse.noise import NoiseOptions

    props = _section(schema, "noise", "options")
    lib = _defaults(NoiseOptions)
    assert set(props) == set(lib)
    for k, v in lib.items():
        assert props[k]["default"] == _norm(v), k
    # config.yaml writes some of them out for the reader: the same values, not others
    for k, v in default_config["noise"]["options"].items():
        assert v == _norm(lib[k]), f"config.yaml noise.options.{k} differs from NoiseOptions"


def test_fusion_schema_is_fusion_config(schema):
    from carfuse.fusion.errors import FusionConfigError
    from carfuse.fusion.estimators import ESTIMATORS, FusionConfig

    props = _section(schema, "fusion", "estimators_config")
    lib = _defaults(FusionConfig)
    assert set(props) <= set(lib)
    for k, p in props.items():
        assert p["default"] == _norm(lib[k]), k
    est = schema["properties"]["fusion"]["$defs"]["estimator"]["enum"]
    assert tuple(est) == ESTIMATORS
    # every integer minimum is the library's: accepted at it, refused below it
    for k, p in props.items():
        if p.get("type") == "integer" and "minimum" in p:
            FusionConfig(**{k: p["minimum"]})
            with pytest.raises(FusionConfigError, match=k):
                FusionConfig(**{k: p["minimum"] - 1})


#: One changed value per fallback key, on a Gauss-Markov base: the reader
#: (carfuse.fusion.noise_model.sensor_error_from) must return another model for each.
_FALLBACK_BASE = {"model": "gauss_markov", "a": 0.8, "k2": 0.02, "sample_time_s": 0.05}
_FALLBACK_VARIANTS = {
    "model": {"model": "random_walk"},
    "a": {"a": 0.7},
    "k2": {"k2": 0.03},
    "sample_time_s": {"sample_time_s": 0.1},
    "beta_per_s": {"beta_per_s": 2.0, "q_continuous": 0.1},
    "q_continuous": {"beta_per_s": 4.4629, "q_continuous": 0.2},
    "r_white": {"r_white": 1e-3},
    "white_var": {"white_var": 1e-3},
    "init_std": {"init_std": 0.5},
}


def test_fallback_noise_keys_are_those_the_reader_reads(schema):
    from carfuse.fusion.noise_model import sensor_error_from

    props = schema["properties"]["noise"]["properties"]["fallback"]["additionalProperties"]
    assert set(props["properties"]) == set(_FALLBACK_VARIANTS)
    base = sensor_error_from(_FALLBACK_BASE, "tachometer")
    for key, change in _FALLBACK_VARIANTS.items():
        assert sensor_error_from({**_FALLBACK_BASE, **change}, "tachometer") != base, key


# ------------------------------------------------------------------ value checks


def _numbers(node, path=()):
    if isinstance(node, bool):
        return
    if isinstance(node, int | float):
        yield path
    elif isinstance(node, dict):
        for k, v in node.items():
            yield from _numbers(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _numbers(v, (*path, i))


def _set(cfg, path, value):
    node = cfg
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


def _key(path) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else ("." if out else "") + str(p)
    return out


def test_nan_and_inf_refused_for_every_number_naming_the_key(default_config, schema_path):
    paths = list(_numbers(default_config))
    assert len(paths) > 100  # every number of config.yaml, not a sample
    for i, path in enumerate(paths):
        for bad in ((math.nan, math.inf, -math.inf)[i % 3],):  # each number, in turn each kind
            cfg = copy.deepcopy(default_config)
            _set(cfg, path, bad)
            with pytest.raises(ConfigError, match=re.escape(f"key '{_key(path)}'")):
                validate_config(cfg, schema_path, source="c.yaml")


def test_nonfinite_in_free_form_sections_named():
    assert list(nonfinite_keys({"vehicle_id": {"settings": {"w": [1.0, math.nan]}}})) == [
        "vehicle_id.settings.w[1]"
    ]


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda c: _set(c, ("scenarios", "paper", "duration_s"), 1e12), "= 2.08e+13 samples"),
        (lambda c: _set(c, ("scenarios", "paper", "sample_time_s"), 1e-300), "limits.max_samples"),
        (lambda c: _set(c, ("scenarios", "paper", "duration_s"), 0.05), "expected at least 2"),
        (lambda c: _set(c, ("fusion", "mc", "n_runs"), 10**12), "key 'fusion.mc.n_runs'"),
        (
            lambda c: (
                _set(c, ("fusion", "mc", "runs_per_shard"), 1)
                or _set(c, ("fusion", "mc", "n_runs"), 20000)
            ),
            "limits.max_jobs",
        ),  # fmt: skip
        (lambda c: _set(c, ("fusion", "mc", "n_runs"), 50000), "Monte-Carlo merge needs"),
        (lambda c: _set(c, ("start_time_ns",), 2**63 - 10**9), "overflows a ROS 2 stamp"),
    ],
)
def test_derived_sizes_checked_against_limits(default_config, schema, mutate, message):
    mutate(default_config)
    with pytest.raises(ConfigError, match=re.escape(message)):
        check_sizes(default_config, schema, "c.yaml")


def test_limits_are_the_users_to_raise(default_config, schema):
    _set(default_config, ("fusion", "mc", "n_runs"), 50000)
    default_config["limits"] = {"max_memory_mb": 64000}
    check_sizes(default_config, schema, "c.yaml")  # a bigger machine, declared


def test_default_and_profiles_pass_the_size_checks(repo, schema_path):
    for prof in ("ci.yaml", "f1tenth.yaml", "husky.yaml"):
        cfg = workflow_config(repo / "config/config.yaml", [str(repo / "config" / prof)])
        validate_config(cfg, schema_path, source=prof)


def test_missing_section_is_a_sentence(default_config, schema_path):
    del default_config["noise"]
    with pytest.raises(ConfigError, match=r"key 'noise': missing; this key is required"):
        validate_config(default_config, schema_path)


# ------------------------------------------------------------------ YAML


def test_yaml_1_2_floats():
    """PyYAML (YAML 1.1) reads these as strings; the config loader as numbers."""
    doc = load_yaml_text("a: 1.0e12\nb: 1e-3\nc: -2E+5\nd: 48e-3\ne: .5\nf: 1_000.5\ng: '1e3'")
    assert doc == {"a": 1e12, "b": 1e-3, "c": -2e5, "d": 0.048, "e": 0.5, "f": 1000.5, "g": "1e3"}
    assert load_yaml_text("x: 12\ny: 0x10\nz: true\nw: 1.2.3")["w"] == "1.2.3"
    assert math.isnan(load_yaml_text("n: .nan")["n"])


def test_yaml_error_names_file_line_and_column(tmp_path):
    (tmp_path / "c.yaml").write_text("seed: 1\nvehicle:\n  r: [0.05\n  L: 0.25\n")
    with pytest.raises(ConfigError, match=r"c\.yaml: line \d+, column \d+: not valid YAML"):
        load_yaml(tmp_path / "c.yaml")
    with pytest.raises(ConfigError, match=r"nope\.yaml: no such config file"):
        load_yaml(tmp_path / "nope.yaml")


def test_workflow_config_merges_as_snakemake(tmp_path):
    (tmp_path / "a.yaml").write_text("x: {p: 1, q: [1, 2]}\ny: 1\n")
    (tmp_path / "b.yaml").write_text("x: {q: [3]}\n")
    cfg = workflow_config(tmp_path / "a.yaml", [str(tmp_path / "b.yaml")], {"y": 2})
    assert cfg == {"x": {"p": 1, "q": [3]}, "y": 2}

"""Versioned artifacts: atomic writes with provenance.

Every rule of the workflow writes its outputs through this module so that

* nothing is ever half-written: data goes to a temporary file in the target's
  directory and is renamed over the target only when complete (``os.replace`` is
  atomic on POSIX within one file system);
* every artifact says where it came from: artifact schema version, carfuse version,
  git commit (and whether the tree was dirty), the sha256 of the parameters (the
  config section the stage used), the sha256 of every input file, the seed and the
  versions of the numerical packages. There is no timestamp, so the same inputs
  give byte-identical artifacts.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import subprocess
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np

from carfuse import __version__
from carfuse.errors import CarfuseError

__all__ = [
    "ARTIFACT_SCHEMA_VERSION",
    "ArtifactError",
    "atomic_write",
    "sha256_file",
    "config_sha256",
    "git_state",
    "package_versions",
    "provenance",
    "to_jsonable",
    "dumps_canonical",
    "write_json_artifact",
    "read_json_artifact",
    "write_sidecar",
]

#: Version of the artifact envelope ``{kind, schema_version, provenance, data}``.
ARTIFACT_SCHEMA_VERSION = 1

#: Packages whose versions are recorded in every artifact's provenance.
TRACKED_PACKAGES = (
    "numpy",
    "scipy",
    "pandas",
    "filterpy",
    "statsmodels",
    "mcap",
    "mcap-ros2-support",
    "rosbags",
    "matplotlib",
    "numba",
)


class ArtifactError(CarfuseError):
    """An artifact is missing, malformed, of the wrong kind or of an unknown version."""


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[Any]:
    """Open a temporary file beside ``path``; on success rename it over ``path``.

    On any exception the temporary file is removed and an existing ``path`` is left
    untouched.

    Parameters
    ----------
    path : path-like
        Final destination; its parent directory is created if needed.
    mode : {"wb", "w"}
        Binary or text mode for the temporary file.

    Yields
    ------
    file object
        Open temporary file; its ``.name`` is the temporary path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        kwargs = {"encoding": "utf-8", "newline": "\n"} if "b" not in mode else {}
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        # mkstemp creates 0600 files; artifacts are ordinary shareable files.
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary *path* beside ``path`` for writers that want a file name.

    The caller writes the file at the yielded path (e.g. ``fig.savefig(tmp)``); on
    success it is renamed over ``path``, on error removed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


__all__.append("atomic_path")


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, paths and tuples to plain JSON types.

    Non-finite floats become the strings ``"nan"``, ``"inf"``, ``"-inf"`` so that the
    output is strict JSON.
    """
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if obj is None or isinstance(obj, str):
        return obj
    raise TypeError(f"cannot store a {type(obj).__name__} in a JSON artifact: {obj!r}")


def dumps_canonical(obj: Any) -> str:
    """Canonical JSON text (sorted keys, fixed separators, trailing newline)."""
    return json.dumps(to_jsonable(obj), sort_keys=True, indent=2, ensure_ascii=False) + "\n"


def config_sha256(params: Any) -> str:
    """sha256 of the canonical JSON form of a configuration section."""
    return hashlib.sha256(dumps_canonical(params).encode()).hexdigest()


def git_state(repo: str | os.PathLike | None = None) -> dict[str, Any]:
    """Commit and dirty flag of the carfuse checkout (``None`` outside a git tree)."""
    root = Path(repo) if repo is not None else Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        status = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return {"git_commit": None, "git_dirty": None}
    return {"git_commit": commit, "git_dirty": bool(status.strip())}


def package_versions(names: Iterable[str] = TRACKED_PACKAGES) -> dict[str, str | None]:
    """Installed versions of the given distributions (``None`` when absent)."""
    out: dict[str, str | None] = {}
    for n in names:
        try:
            out[n] = importlib_metadata.version(n)
        except importlib_metadata.PackageNotFoundError:
            out[n] = None
    return out


def provenance(
    stage: str,
    inputs: Iterable[str | os.PathLike] = (),
    params: Any = None,
    seed: int | None = None,
) -> dict[str, Any]:
    """Provenance record for an artifact of ``stage``.

    Parameters
    ----------
    stage : str
        Stage name (``simulate``, ``motor_id``, ...).
    inputs : iterable of path-like
        Input files; each is hashed (sha256). Keys are the paths as given.
    params : JSON-able, optional
        The configuration the stage used; stored in full and hashed.
    seed : int, optional
        Random seed of the stage, if any.
    """
    rec: dict[str, Any] = {
        "artifact_schema": ARTIFACT_SCHEMA_VERSION,
        "stage": stage,
        "carfuse_version": __version__,
        **git_state(),
        "config_sha256": config_sha256(params),
        "params": to_jsonable(params),
        "inputs": {os.fspath(p): sha256_file(p) for p in inputs},
        "seed": None if seed is None else int(seed),
        "packages": package_versions(),
    }
    return rec


def write_json_artifact(
    path: str | os.PathLike,
    kind: str,
    data: Any,
    prov: Mapping[str, Any],
    schema_version: int = 1,
) -> Path:
    """Write ``{"kind", "schema_version", "provenance", "data"}`` atomically as JSON.

    Parameters
    ----------
    path : path-like
    kind : str
        What the artifact holds (``motor_model``, ``metrics``, ``noise_model``, ...).
    data : JSON-able
        The payload (numpy arrays and scalars are converted).
    prov : mapping
        From :func:`provenance`.
    schema_version : int
        Version of this kind's payload layout; bump when the layout changes.
    """
    doc = {
        "kind": kind,
        "schema_version": int(schema_version),
        "provenance": dict(prov),
        "data": data,
    }
    text = dumps_canonical(doc)
    with atomic_write(path, "w") as fh:
        fh.write(text)
    return Path(path)


def read_json_artifact(
    path: str | os.PathLike, kind: str | None = None, schema_version: int | None = None
) -> dict[str, Any]:
    """Read a JSON artifact and check its envelope.

    Returns
    -------
    dict
        The whole document; the payload is under ``"data"``.

    Raises
    ------
    ArtifactError
        Naming the file and the field that is missing or unexpected.
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise ArtifactError(f"{p}: artifact not found") from exc
    except json.JSONDecodeError as exc:
        raise ArtifactError(f"{p}: not valid JSON ({exc.msg} at line {exc.lineno})") from exc
    if not isinstance(doc, dict):
        raise ArtifactError(f"{p}: expected a JSON object at top level, got {type(doc).__name__}")
    for field in ("kind", "schema_version", "provenance", "data"):
        if field not in doc:
            raise ArtifactError(f"{p}: field '{field}' missing; not a carfuse artifact")
    if kind is not None and doc["kind"] != kind:
        raise ArtifactError(f"{p}: field 'kind' is {doc['kind']!r}, expected {kind!r}")
    if schema_version is not None and doc["schema_version"] != schema_version:
        raise ArtifactError(
            f"{p}: field 'schema_version' is {doc['schema_version']!r}, this carfuse reads "
            f"{schema_version} (re-run the stage that wrote it)"
        )
    return doc


def write_sidecar(path: str | os.PathLike, prov: Mapping[str, Any]) -> Path:
    """Write ``<path>.meta.json`` holding the provenance of a binary artifact."""
    side = Path(os.fspath(path) + ".meta.json")
    with atomic_write(side, "w") as fh:
        fh.write(dumps_canonical({"artifact": Path(path).name, "provenance": dict(prov)}))
    return side

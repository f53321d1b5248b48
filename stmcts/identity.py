"""What a run was made from: its resolved config, the content of every file it read, and the
package's version. Resume skips a completed run only when all three match, and ``stmcts plot``
compares runs by them, so a result is never kept, or pooled, for inputs it was not made from.

* **Config**: the job's config with every interpolation resolved, so that an edited preset in a
  ``--config-dir`` or a changed default shows, though the command line is the same. Only the keys
  that say how to run, not what (:data:`HOW_NOT_WHAT`), are left out.
* **Inputs**: a SHA-256 of each file the config names (any string value that names an existing
  file, such as a NetCDF current), and of the source of every plugged-in class outside this
  package (its defaults and its code live there).
* **Parts**: the planner, model, current and field as built, every field with its value, so
  that a default changed in code shows wherever it is defined (a plug-in's base class too).
* **Version**: this package's. A development checkout keeps one version across its commits: after
  changing the code, rerun with ``output.resume=false``.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import math
from pathlib import Path
from typing import Any

#: Overrides that say how to run, not what: they make no other run.
HOW_NOT_WHAT = ("output.resume", "output.overwrite", "output.progress")

_hashes: dict[tuple, str] = {}  # (path, size, mtime_ns) -> digest, for sweeps in one process


def _file_hash(path: Path) -> str:
    st = path.stat()
    key = (str(path), st.st_size, st.st_mtime_ns)
    if key not in _hashes:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        _hashes[key] = h.hexdigest()
    return _hashes[key]


def _walk(node: Any, prefix: str = ""):
    """(dotted key, value) of every leaf; list items as key[i]."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _walk(v, f"{prefix}{k}.")
    elif isinstance(node, (list, tuple)):
        for i, v in enumerate(node):
            yield from _walk(v, f"{prefix[:-1]}[{i}].")
    else:
        yield prefix[:-1], node


def _source(target: str) -> Path | None:
    """The source file of the module a plugged-in ``_target_`` lives in (None for this package's
    own modules, or one that cannot be found: building the part reports that)."""
    module = target.rsplit(".", 1)[0]
    if module == "stmcts" or module.startswith("stmcts."):
        return None
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return None
    origin = getattr(spec, "origin", None) if spec else None
    return Path(origin) if origin and Path(origin).is_file() else None


def inputs(config: dict, cwd: Path) -> dict[str, str]:
    """{dotted key: SHA-256} of every file the config names or plugs in."""
    out = {}
    for key, value in _walk(config):
        if not isinstance(value, str) or not value or len(value) > 4096 or "\x00" in value:
            continue
        path = None
        if key.endswith("_target_"):
            path = _source(value)
        elif value.startswith("pkg:"):  # a file shipped with the package (stmcts/data/)
            from importlib.resources import files

            p = Path(str(files("stmcts").joinpath("data", value[4:])))
            path = p if p.is_file() else None
        else:
            p = Path(value).expanduser()
            p = p if p.is_absolute() else cwd / p
            try:
                path = p if p.is_file() else None
            except OSError:  # a name too long for the file system: not a file
                path = None
        if path is not None:
            try:
                out[key] = _file_hash(path)
            except OSError:
                pass  # unreadable here: the part that reads it will say so
    return out


def _plain(x: Any) -> Any:
    """JSON-safe and canonical: non-finite floats as strings."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return repr(x)
    return x


def job_config(config: dict) -> dict:
    """The config as it defines the run: without HOW_NOT_WHAT."""
    out = json.loads(json.dumps(_plain(config)))
    for key in HOW_NOT_WHAT:
        section, leaf = key.split(".")
        if isinstance(out.get(section), dict):
            out[section].pop(leaf, None)
    return out


def version() -> str:
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as v

    try:
        return v("stmcts")
    except PackageNotFoundError:
        return "unknown"


def of(config: dict, cwd: Path, parts: dict | None = None) -> dict[str, Any]:
    """The identity of the run `config` (a resolved job config, without Hydra's node) defines:
    ``{"config", "inputs", "parts", "stmcts", "digest"}``. `parts` holds the pluggable parts as
    built (stmcts.components.to_node: every field, defaults included, wherever they are defined)."""
    built = json.loads(json.dumps(_plain(parts or {}), default=repr))
    ident = {"config": job_config(config), "inputs": inputs(config, cwd), "parts": built, "stmcts": version()}
    text = json.dumps(ident, sort_keys=True, separators=(",", ":"))
    return {**ident, "digest": hashlib.sha256(text.encode()).hexdigest()}


def difference(manifest: dict, ident: dict) -> str | None:
    """What differs between the run a manifest records and `ident`, in words; None if nothing."""
    old = manifest.get("identity")
    if not isinstance(old, dict) or "digest" not in old:
        return "the run records no identity (an older stmcts wrote it)"
    if old.get("digest") == ident["digest"]:
        return None
    if old.get("stmcts") != ident["stmcts"]:
        return f"stmcts {old.get('stmcts')} made it, this is {ident['stmcts']}"
    a = dict(_walk(manifest.get("config") or {}))
    b = dict(_walk(ident["config"]))
    for k in sorted(set(a) | set(b)):
        if a.get(k, "(unset)") != b.get(k, "(unset)"):
            return f"{k} was {a.get(k, '(unset)')!r}, is {b.get(k, '(unset)')!r}"
    pa, pb = dict(_walk(old.get("parts") or {})), dict(_walk(ident["parts"]))
    for k in sorted(set(pa) | set(pb)):
        if pa.get(k, "(unset)") != pb.get(k, "(unset)"):
            return f"the built {k} was {pa.get(k, '(unset)')!r}, is {pb.get(k, '(unset)')!r}"
    ia, ib = old.get("inputs") or {}, ident["inputs"]
    for k in sorted(set(ia) | set(ib)):
        if ia.get(k) != ib.get(k):
            if k not in ia or k not in ib:
                return f"{k} names {'a file' if k in ib else 'no file'} now"
            if k.endswith("_target_"):
                return f"the source of {b.get(k)} ({k}) has changed"
            return f"the file {k} names has changed"
    return "its identity differs"

"""The compiled core's cache key covers every file its compiled code is built from: a change in any
module of stmcts/planners/core, or in a file the compiled code takes a constant from, makes the
whole cache stale. Numba's own check sees only the function's own file, while a compiled
function links in the code of the functions it calls, from other modules.

Tested through the key (stmcts.jitcache.source_key over stmcts.planners.core.jit.core_files)
and Numba's index check against it, without compiling anything."""

import ast
import copy
import importlib
import shutil
from pathlib import Path

import pytest
from numba.core.dispatcher import Dispatcher

import stmcts
from stmcts.jitcache import source_key
from stmcts.planners.core.jit import core_files

PACKAGE = Path(stmcts.__file__).resolve().parent
CORE = PACKAGE / "planners" / "core"
MODULES = sorted(p.stem for p in CORE.glob("*.py") if p.stem not in ("__init__", "__main__"))


def _copies(tmp_path: Path) -> list[Path]:
    """The key's files copied into tmp_path/stmcts, as they lie in the package."""
    out = []
    for f in core_files():
        target = tmp_path / "stmcts" / f.relative_to(PACKAGE)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(f, target)
        out.append(target)
    return out


def _imported_files(module: Path) -> set[Path]:
    """The files of the stmcts modules that `module` imports at its top."""
    out = set()
    for node in ast.parse(module.read_text()).body:
        names = [node.module] if isinstance(node, ast.ImportFrom) and node.module else \
            [a.name for a in node.names] if isinstance(node, ast.Import) else []
        for name in names:
            if name.split(".")[0] == "stmcts":
                spec = importlib.util.find_spec(name)
                out.add(Path(spec.origin).resolve())
    return out


def test_the_key_covers_every_module_of_the_core_and_every_file_its_compiled_code_imports():
    files = set(core_files())
    assert set(CORE.glob("*.py")) <= files
    compiled = [f for f in CORE.glob("*.py") if "stmcts.planners.core.jit import" in f.read_text()]
    assert len(compiled) >= 7, compiled
    for f in compiled:
        missing = _imported_files(f) - files
        assert not missing, (f.name, missing)


@pytest.mark.parametrize("name", MODULES)
def test_a_change_in_any_module_of_the_core_changes_the_key(tmp_path, name):
    files = _copies(tmp_path)
    before = source_key(files)
    assert source_key(core_files()) == before  # where the files lie does not matter, only what they hold
    module = tmp_path / "stmcts" / "planners" / "core" / f"{name}.py"
    text = module.read_text()
    module.write_text(text.replace("\n", "\n\n", 1))  # a blank line more
    assert source_key(files) != before
    module.write_text(text)
    assert source_key(files) == before


def test_every_compiled_function_of_the_core_is_stamped_with_the_key():
    key = source_key(core_files())
    found = []
    for name in MODULES:
        module = importlib.import_module(f"stmcts.planners.core.{name}")
        for value in vars(module).values():
            if isinstance(value, Dispatcher) and value.py_func.__module__ == module.__name__:
                found.append(value)
                assert value._cache._cache_file._source_stamp == key, value
    assert len(found) >= 40, len(found)


def test_an_index_written_before_a_change_in_a_module_is_stale(tmp_path):
    """Numba's check of the search's index (what _cached reads) against the key: current as
    written, stale once any module of the core holds something else."""
    from stmcts.planners.core import iterate

    index = copy.copy(iterate._cache._cache_file)  # the same stamp, in another folder
    index._cache_path = str(tmp_path)
    index._index_path = str(tmp_path / "tree.iterate-1.py311.nbi")
    index._save_index({"a signature": "its data file"})
    assert index._load_index() == {"a signature": "its data file"}
    files = _copies(tmp_path / "src")
    module = tmp_path / "src" / "stmcts" / "planners" / "core" / "linalg.py"
    module.write_text(module.read_text() + "\n")
    changed = copy.copy(index)
    changed._source_stamp = source_key(files)
    assert changed._load_index() == {}
    assert index._load_index() == {"a signature": "its data file"}


def test_the_splatting_is_stamped_with_its_own_files():
    from stmcts.splat import median_shift_splat

    key = source_key([PACKAGE / "splat.py", PACKAGE / "jitcache.py"])
    assert median_shift_splat._cache._cache_file._source_stamp == key

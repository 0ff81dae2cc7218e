"""Plug-ins: a user's effects loaded from outside the package.

``--plugin FILE.py`` imports a Python file, ``--plugin package.module`` an importable
module; either registers its effects (an ``Effect`` subclass decorated with
``@register``) in the catalogue, which then takes them like its own: in ``--effects``,
``--set``, machine files and the diagnosis' candidates. Installed packages declare theirs
in the entry-point group ``twin.effects`` (twin.core.catalogue.load_entry_points) and
need no option. A file is imported under a name made from its resolved path, so the same
file in another process (a batch worker) is the same module and its compiled laws are
found in the cache again.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import re
import sys
from pathlib import Path

from twin.core.catalogue import ORIGIN, REGISTRY, load_entry_points, registered_by
from twin.core.errors import UsageError

_LOADED: dict[str, list[str]] = {}     # canonical spec -> the effects it registered


def is_file(spec: str) -> bool:
    """Whether a plug-in spec names a file (FILE.py, or a path) rather than a module."""
    return spec.endswith(".py") or "/" in spec or "\\" in spec


def canonical(spec: str) -> str:
    """The spec as another process in another folder can load it: a file's absolute path,
    a module's dotted name."""
    spec = spec.strip()
    return str(Path(spec).expanduser().resolve()) if is_file(spec) else spec


def module_name(path: Path) -> str:
    """The module name of a plug-in file: its stem and a hash of its text, so that the same
    file is the same module in every process and folder (its compiled laws are cached once)."""
    stem = re.sub(r"\W", "_", path.stem)
    return f"twin_plugin_{stem}_{hashlib.sha1(path.read_bytes()).hexdigest()[:10]}"


def load(spec: str) -> list[str]:
    """Import the plug-in ``spec`` (FILE.py or package.module); return the names of the
    effects it registered. Loading one again does nothing while its effects are registered
    (a test that unregistered them gets them back)."""
    key = canonical(spec)
    if key in _LOADED and all(n in REGISTRY for n in _LOADED[key]):
        return _LOADED[key]
    if is_file(spec) and not Path(key).is_file():
        raise UsageError(f"--plugin {spec}: no such file")
    name = module_name(Path(key)) if is_file(spec) else key
    try:
        added = registered_by(lambda: _import(spec, key, name), spec.strip())
    except ModuleNotFoundError as e:
        if is_file(spec) or not (e.name and key.startswith(e.name)):
            raise UsageError(f"--plugin {spec}: importing it failed: {e}") from None
        raise UsageError(f"--plugin {spec}: no module named {e.name!r} (give FILE.py or an importable "
                         f"package.module)") from None
    except Exception as e:
        raise UsageError(f"--plugin {spec}: importing it failed: {type(e).__name__}: {_where(e)}{e}") from None
    added += [n for n, c in REGISTRY.items() if c.__module__ == name and n not in added]  # imported before
    if not added:
        raise UsageError(f"--plugin {spec}: it registers no effect (decorate an Effect subclass with "
                         f"@register from twin.effects)")
    for n in added:
        ORIGIN.setdefault(n, spec.strip())
    _LOADED[key] = added
    return added


def _import(spec: str, key: str, name: str) -> None:
    """Import (or, when its effects were unregistered since, run again) the plug-in module."""
    old = sys.modules.get(name)
    if old is not None and any(c.__module__ == name for c in REGISTRY.values()):
        return
    if not is_file(spec):
        if old is None:
            importlib.import_module(name)
        else:
            importlib.reload(old)
        return
    loader_spec = importlib.util.spec_from_file_location(name, key)
    module = importlib.util.module_from_spec(loader_spec)
    sys.modules[name] = module
    try:
        loader_spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(name, None)
        raise


def _where(e: Exception) -> str:
    """'FILE line N: ' of the innermost frame of a plug-in's error outside twin and the
    import machinery (the plug-in's own line), or ''."""
    twin_dir = str(Path(__file__).resolve().parents[1])
    tb, found = e.__traceback__, None
    while tb is not None:
        file = tb.tb_frame.f_code.co_filename
        if not file.startswith(("<", twin_dir)):
            found = tb
        tb = tb.tb_next
    if found is None:
        return ""
    return f"{Path(found.tb_frame.f_code.co_filename).name} line {found.tb_lineno}: "


def unload(spec: str) -> None:
    """Unregister the effects a plug-in loaded (tests: leave the catalogue as it was)."""
    from twin.core.catalogue import unregister
    for n in _LOADED.pop(canonical(spec), []):
        unregister(n)
        ORIGIN.pop(n, None)


def load_all(specs) -> list[str]:
    """Load each plug-in of ``specs`` (a list, or None) and the installed packages' entry
    points; the effect names they added."""
    added = load_entry_points()
    for spec in dict.fromkeys(specs or []):
        added += load(spec)
    return added

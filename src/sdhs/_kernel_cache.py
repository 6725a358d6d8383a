"""Where numba keeps sdhs's compiled kernels.

numba's on-disk cache (``cache=True``) is invalidated per source file, not per dependency:
a kernel in one module that inlined a function from another module that has since changed
would be loaded stale. sdhs therefore keys its cache directory by a digest of the source
files kernels compile from (those that import numba and every sdhs module they import,
transitively), so that any change to any kernel gives a fresh cache, an unchanged tree reuses
the warm one, and editing the CLI, the monitor or the reports does not recompile anything. Set before numba compiles anything (at ``import sdhs``).
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path


_USES_NUMBA = re.compile(rb"^[ \t]*(?:import|from)[ \t]+numba\b", re.M)
_IMPORT = re.compile(rb"^(?:from\s+(sdhs(?:\.\w+)*)\s+import\s+([\w, ()]+)|import\s+(sdhs(?:\.\w+)*))", re.M)


def _module_file(pkg_dir: Path, dotted: str) -> Path | None:
    parts = dotted.split(".")[1:]
    base = pkg_dir.joinpath(*parts)
    for cand in (base.with_suffix(".py"), base / "__init__.py"):
        if cand.is_file():
            return cand
    return None


def kernel_sources(pkg_dir: Path) -> list[Path]:
    """The files that numba kernels may compile from: every module that imports numba, and
    every sdhs module those import at module level, transitively (a kernel sees only module
    globals, and freezes them into its compiled code; imports inside Python functions are
    not visible to kernels and are not followed)."""
    todo = [p for p in pkg_dir.rglob("*.py") if _USES_NUMBA.search(p.read_bytes())]
    seen: set[Path] = set()
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        for m in _IMPORT.finditer(p.read_bytes()):
            mod = (m.group(1) or m.group(3)).decode()
            found = [_module_file(pkg_dir, mod)]
            if m.group(2):  # "from sdhs.pkg import module" names submodules too
                for name in re.split(r"[\s,()]+", m.group(2).decode()):
                    if name:
                        found.append(_module_file(pkg_dir, f"{mod}.{name}"))
            todo.extend(f for f in found if f is not None and f not in seen)
    return sorted(seen)


def _digest(pkg_dir: Path) -> str:
    h = hashlib.sha1()
    for p in kernel_sources(pkg_dir):
        h.update(str(p.relative_to(pkg_dir)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def configure() -> str | None:
    """Point numba's cache at ``<base>/sdhs-<digest>``; returns the directory (None if unwritable)."""
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "sdhs", "numba"
    )
    name = f"sdhs-{_digest(Path(__file__).resolve().parent)}"
    # a child process inherits NUMBA_CACHE_DIR already pointing at this directory: use it as it
    # is (the units must load what the supervisor compiled, not nest a cache of their own)
    path = base if os.path.basename(os.path.normpath(base)) == name else os.path.join(base, name)
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return None
    os.environ["NUMBA_CACHE_DIR"] = path
    try:  # numba already imported: its config is read when each kernel's cache is set up
        import sys

        if "numba" in sys.modules:
            sys.modules["numba"].config.CACHE_DIR = path
    except AttributeError:
        pass
    return path


def freeze_kernels() -> int:
    """Forbid compiling (and loading from the cache) any further signature of sdhs's kernels in
    this process: a unit calls this after its warm-up, so that a kernel called in the loop with
    types the warm-up did not cover fails at once (TypeError) instead of stalling the loop for
    the compile. Returns the number of kernels frozen."""
    import sys

    n = 0
    for name, mod in list(sys.modules.items()):
        if not name.startswith("sdhs.") or mod is None:
            continue
        for obj in list(vars(mod).values()):
            # numba dispatchers (duck-typed: this module stays out of the kernel digest); one never
            # called has no signature and stays as it is (numba cannot freeze it)
            if callable(getattr(obj, "disable_compile", None)) and getattr(obj, "_can_compile", False) and obj.signatures:
                obj.disable_compile()
                n += 1
    return n

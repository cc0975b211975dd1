"""The system C compiler, for what steerguard compiles: the compiled closed loop
(:mod:`steerguard.sim.fast`) and the generated controller (:mod:`steerguard.control.codegen`).
"""

from __future__ import annotations

import functools
import os
import shutil

__all__ = ["find_compiler"]


def find_compiler() -> str | None:
    """The system C compiler (``$CC``, else ``cc``, ``gcc``, ``clang``), None if none
    (looked up once per ``$CC`` and ``$PATH``)."""
    return _which(os.environ.get("CC"), os.environ.get("PATH"))


@functools.lru_cache(maxsize=8)
def _which(cc: str | None, path: str | None) -> str | None:
    for name in (cc, "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None

"""Locates the compiled extension: inside the package normally; BOUNDTREE_CORE_PATH (a path
to a built _core*.so) overrides it, for running the tests against a CMake build tree."""

import importlib.util
import os
import sys


def load():
    if "boundtree._core" in sys.modules:
        return sys.modules["boundtree._core"]
    path = os.environ.get("BOUNDTREE_CORE_PATH")
    if path:
        spec = importlib.util.spec_from_file_location("boundtree._core", path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules["boundtree._core"] = mod
        spec.loader.exec_module(mod)
        return mod
    from . import _core  # noqa: F401

    return _core

"""Wheel build hook: ship the compiled C libraries, so that the first run compiles nothing.

The compiled code takes the model parameters as an input, so the libraries do not depend on
the model, only on the CasADi version, the compiler and the platform. This hook runs
``python -m acrobot_ocp.prebuild`` (one default comparison with an empty cache) and installs
the cache it fills as ``acrobot_ocp/_prebuilt``, read by the package before it compiles
anything (see ``acrobot_ocp/disk_cache.py``). The wheel is then tagged for this platform.

A prebuild that fails (no C compiler, a failing solve) does not fail the build: the wheel is
then pure Python and the package compiles at run time, as it always can. Editable installs
skip the hook: a development checkout keeps its user cache. ``ACROBOT_OCP_NO_PREBUILD=1``
skips it too. pip builds in an isolated environment whose packages it puts on ``PYTHONPATH``;
the source tree is added in front of them, not in their place.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from hatchling.builders.hooks.plugin.interface import BuildHookInterface


class PrebuildHook(BuildHookInterface):
    """Fill ``acrobot_ocp/_prebuilt`` of a standard wheel with the default compiled cache."""

    def initialize(self, version: str, build_data: dict[str, Any]) -> None:
        self._folder: str | None = None
        if version == "editable" or os.environ.get("ACROBOT_OCP_NO_PREBUILD") == "1":
            return
        folder = tempfile.mkdtemp(prefix="acrobot_ocp_prebuilt_")
        path = os.pathsep.join(p for p in (self.root, os.environ.get("PYTHONPATH")) if p)
        env = {**os.environ, "PYTHONPATH": path, "MPLBACKEND": "Agg"}
        command = [sys.executable, "-m", "acrobot_ocp.prebuild", folder]
        try:
            proc = subprocess.run(
                command, env=env, capture_output=True, text=True, check=False, timeout=1800
            )
            why = (proc.stderr.strip().splitlines() or ["prebuild failed"])[-1]
            failed = proc.returncode != 0
        except subprocess.TimeoutExpired:
            why, failed = "the prebuild took over 30 min", True
        if failed or not any(Path(folder).glob("*.so")):
            self.app.display_warning(
                f"acrobot_ocp: no prebuilt libraries (they compile at the first run): {why}"
            )
            shutil.rmtree(folder, ignore_errors=True)
            return
        self.app.display_info(why)
        self._folder = folder
        build_data["force_include"][folder] = "acrobot_ocp/_prebuilt"
        build_data["pure_python"] = False
        build_data["infer_tag"] = True

    def finalize(self, version: str, build_data: dict[str, Any], artifact_path: str) -> None:
        if self._folder is not None:
            shutil.rmtree(self._folder, ignore_errors=True)

"""External tools some tests need (cmake, valgrind, a C compiler).

On a developer machine a missing tool skips the test that needs it, saying which tool. Under CI
(environment ``CI=true``, set by .ci/run and by every common CI service) a missing tool fails the
test instead: ``ci/install.sh`` installs the tools or refuses to continue, so a check never
disappears quietly.
"""

from __future__ import annotations

import os
import shutil

import pytest


def in_ci() -> bool:
    """True under CI (``CI`` set to ``true`` or ``1``)."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1")


def require_tool(tool: str) -> str:
    """The path of ``tool``; if it is missing, skip the calling test (fail it under CI)."""
    path = shutil.which(tool)
    if path is None:
        why = f"{tool} not installed (ci/install.sh installs it)"
        if in_ci():
            pytest.fail(f"{why}: CI=true requires it", pytrace=False)
        pytest.skip(why)
    return path

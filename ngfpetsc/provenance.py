"""What identifies the code that produced a result: version, a hash of the package's sources,
and, in a git checkout, the commit and whether the work tree differs from it.

The source hash is what a sweep's point fingerprint compares (``ngfpetsc.sweep.fingerprint``):
the version string alone stayed 0.1.0 through every change of the scheme, so a sweep resumed
after a code change reused the old code's results. Every summary.json carries :func:`code`.
"""
from __future__ import annotations

import hashlib
import subprocess
from functools import lru_cache
from pathlib import Path

from . import __version__

PACKAGE = Path(__file__).resolve().parent


@lru_cache(maxsize=1)
def source_hash() -> str:
    """SHA-256 over the names and contents of the package's ``*.py`` files, in sorted order."""
    h = hashlib.sha256()
    for path in sorted(PACKAGE.rglob("*.py")):
        h.update(path.relative_to(PACKAGE).as_posix().encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()


@lru_cache(maxsize=1)
def git_state() -> dict:
    """``{"commit": sha, "dirty": bool}`` of the checkout holding the package, or {} outside
    one (an installed copy, no git)."""
    def git(*args):
        return subprocess.run(["git", *args], cwd=PACKAGE, capture_output=True, text=True,
                              timeout=10)
    try:
        head = git("rev-parse", "HEAD")
        if head.returncode != 0:
            return {}
        status = git("status", "--porcelain", "--untracked-files=no", "--", ".")
        return {"commit": head.stdout.strip(), "dirty": bool(status.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {}


def code() -> dict:
    """The code's identity for a result file: version, source hash, git commit and dirty flag."""
    return {"ngfpetsc_version": __version__, "source_sha256": source_hash(), **git_state()}

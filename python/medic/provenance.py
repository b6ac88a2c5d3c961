"""What produced a result file: the command, the commit of the checkout, the machine and the UTC
date, stamped into ``medic experiment``'s ``run.json`` and ``medic bench``'s JSON."""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

__all__ = ["commit", "describe", "stamp"]


def commit() -> str | None:
    """The checkout's HEAD commit, with "-dirty" when tracked files differ from it (None
    outside a git checkout)."""
    here = Path(__file__).parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, check=True
        ).stdout.strip()
        changed = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return f"{head}-dirty" if changed else head


def stamp(command: str, commit: str | None) -> dict[str, Any]:
    """``command``, the ``commit`` it ran at (taken when it started), this machine and now."""
    return {
        "command": command,
        "commit": commit,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }


def describe(record: dict[str, Any]) -> str:
    """One line naming what :func:`stamp` recorded: the command, the commit (shortened; marked
    when tracked files differed), the machine and the date."""
    head, _, dirty = (record["commit"] or "unknown").partition("-")
    commit = f"`{head[:10]}`" + (" with uncommitted changes to tracked files" if dirty else "")
    machine = f"{record['machine']['platform']}, {record['machine']['cpus']} CPUs"
    return f"`{record['command']}` at commit {commit} on {machine}, {record['date']}"

"""This build's version: the installed distribution's version, plus the git commit when run from a checkout.

`ddsmc --version` prints it; it is in the agent's first log line, in every flight-log segment header
(`agent_version`) and in every diag message, and the leader refuses to START a swarm whose drones report
different versions (agent/leader.py). A field install is a wheel (no .git): the release version alone.
A development checkout (editable install) adds `+g<commit>` so two engineers' builds never compare equal by
accident. The commit is read from .git's files (no git process): HEAD, the ref it names, or packed-refs.
"""

from __future__ import annotations

import functools
from importlib import metadata
from pathlib import Path

DIST = "ddsmc-swarm"


def _git_dir(root: Path) -> Path | None:
    dot = root / ".git"
    if dot.is_dir():
        return dot
    if dot.is_file():  # a worktree: "gitdir: /path/to/.git/worktrees/NAME"
        text = dot.read_text().strip()
        if text.startswith("gitdir:"):
            return Path(text.removeprefix("gitdir:").strip())
    return None


def git_commit(root: Path) -> str | None:
    """The commit HEAD names in the checkout at `root` (None outside a checkout)."""
    try:
        gd = _git_dir(root)
        if gd is None:
            return None
        head = (gd / "HEAD").read_text().strip()
        if not head.startswith("ref:"):
            return head or None
        ref = head.removeprefix("ref:").strip()
        common = gd
        if (gd / "commondir").is_file():
            common = (gd / (gd / "commondir").read_text().strip()).resolve()
        for base in (gd, common):
            if (base / ref).is_file():
                return (base / ref).read_text().strip()
        packed = common / "packed-refs"
        if packed.is_file():
            for line in packed.read_text().splitlines():
                sha, _, name = line.partition(" ")
                if name == ref:
                    return sha
    except OSError:
        return None
    return None


@functools.cache
def version() -> str:
    try:
        base = metadata.version(DIST)
    except metadata.PackageNotFoundError:
        base = "0+unknown"
    commit = git_commit(Path(__file__).resolve().parents[1])
    return f"{base}+g{commit[:10]}" if commit else base

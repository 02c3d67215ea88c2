"""The code's shape, checked mechanically: what imports what, who writes whose attributes, what the
pure layers touch, where the environment is read, and how long a module may grow."""

from __future__ import annotations

import ast
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("agent", "sitl")
MAX_LINES = 450
LONG_REASON = "Long on purpose:"
"""A module above MAX_LINES says why in its docstring, after these words."""
SYSTEMD_ENV = frozenset({"NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID", "STATE_DIRECTORY", "JOURNAL_STREAM"})
"""The only environment variables the agent reads: what systemd hands a service."""


def modules(*packages: str) -> Iterator[tuple[str, Path, ast.Module]]:
    for pkg in packages:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            yield name, path, ast.parse(path.read_text(), str(path))


def imported(tree: ast.Module) -> Iterator[tuple[int, str, list[str]]]:
    """(line, module, names) of every import, also inside functions."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name, []
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module, [a.name for a in node.names]


def private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_no_module_imports_a_private_name_from_another():
    found = [f"{path.relative_to(ROOT)}:{line}: {mod}.{n}"
             for _, path, tree in modules("agent", "sitl", "bench")
             for line, mod, names in imported(tree) for n in names
             if private(n) or any(private(part) for part in mod.split("."))]
    assert not found, found


def test_the_agent_never_imports_the_simulator_except_in_its_command_table():
    """sitl builds on agent (it flies the agent's law and its processes); agent/cli.py, the command
    table, is the one module that knows both, and it takes only sitl's commands."""
    found = []
    for name, path, tree in modules("agent"):
        for line, mod, _ in imported(tree):
            if (mod == "sitl" or mod.startswith("sitl.")) and not (name == "agent.cli" and mod == "sitl.commands"):
                found.append(f"{path.relative_to(ROOT)}:{line}: {mod}")
    assert not found, found


def test_the_flying_agent_loads_no_simulator_module():
    code = ("import sys, agent.cli, agent.app\n"
            "print(sorted(m for m in sys.modules if m == 'sitl' or m.startswith('sitl.')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "['sitl', 'sitl.commands']", out.stdout


def test_no_module_writes_another_objects_private_attributes():
    found = []
    for _, path, tree in modules(*PACKAGES):
        for node in ast.walk(tree):
            targets = node.targets if isinstance(node, ast.Assign) else \
                [node.target] if isinstance(node, ast.AugAssign | ast.AnnAssign) else []
            for t in targets:
                if isinstance(t, ast.Attribute) and private(t.attr) and not (
                        isinstance(t.value, ast.Name) and t.value.id in ("self", "cls")):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {ast.unparse(t)}")
    assert not found, found


@pytest.mark.parametrize("layer", ["agent.control", "agent.runtime", "agent.records", "agent.formation"])
def test_the_pure_layers_touch_no_io(layer):
    """No sockets, threads, files, clocks or other layers' adapters: plain values in, plain values out."""
    banned = ("asyncio", "socket", "threading", "zenoh", "mavsdk", "rerun", "pymavlink", "agent.io",
              "agent.app", "agent.observability", "agent.commands", "agent.config", "sitl", "time", "os", "subprocess")
    found = [f"{path.relative_to(ROOT)}:{line}: {mod}"
             for name, path, tree in modules("agent") if name == layer or name.startswith(layer + ".")
             for line, mod, _ in imported(tree) if any(mod == b or mod.startswith(b + ".") for b in banned)]
    assert not found, found


def test_only_the_systemd_adapters_read_the_environment():
    readers = {"agent/app.py", "agent/io/notify.py", "agent/io/journal_log.py"}
    found, keys = [], set()
    for _, path, tree in modules("agent"):
        rel = str(path.relative_to(ROOT))
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr in ("environ", "getenv") and \
                    isinstance(node.value, ast.Name) and node.value.id == "os" and rel not in readers:
                found.append(f"{rel}:{node.lineno}")
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.isupper() and \
                    node.value.startswith(("DDSMC_", "NOTIFY_", "WATCHDOG_", "STATE_DIR", "JOURNAL_")):
                keys.add(node.value)
    assert not found, found
    assert keys <= SYSTEMD_ENV, sorted(keys - SYSTEMD_ENV)


PENDING_LONG: dict[str, str] = {}
"""Modules past the size without a reason yet, each with who resolves it; delete the entry then."""


def test_no_module_grows_past_its_size_without_saying_why():
    long = [rel for _, path, tree in modules(*PACKAGES)
            if len(path.read_text().splitlines()) > MAX_LINES
            and LONG_REASON not in (ast.get_docstring(tree) or "")
            and (rel := str(path.relative_to(ROOT))) not in PENDING_LONG]
    assert not long, long


def test_every_pending_long_module_is_still_pending():
    resolved = [rel for rel in PENDING_LONG
                if len((ROOT / rel).read_text().splitlines()) <= MAX_LINES
                or LONG_REASON in (ast.get_docstring(ast.parse((ROOT / rel).read_text())) or "")]
    assert not resolved, f"resolved, delete from PENDING_LONG: {resolved}"

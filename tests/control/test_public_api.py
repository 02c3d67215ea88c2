"""Meta-tests in python-control's spirit: the control core's public API is documented, pure and strict."""

import ast
import importlib
import inspect
import pkgutil
from pathlib import Path

import pytest

import agent.control

MODULES = [m.name for m in pkgutil.iter_modules(agent.control.__path__)]
FORBIDDEN = {"asyncio", "zenoh", "mavsdk", "rerun", "socket", "time", "threading", "logging", "pymavlink"}


@pytest.mark.parametrize("name", MODULES)
def test_every_public_class_and_function_is_documented(name: str) -> None:
    mod = importlib.import_module(f"agent.control.{name}")
    assert mod.__doc__, f"agent.control.{name} has no module docstring"
    for attr, obj in vars(mod).items():
        if attr.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
            continue
        if inspect.isclass(obj) or inspect.isfunction(obj):
            assert obj.__doc__, f"{name}.{attr} has no docstring"


@pytest.mark.parametrize("name", MODULES)
def test_control_core_imports_no_io(name: str) -> None:
    """Nothing in agent/control touches sockets, clocks, threads or the outside libraries."""
    tree = ast.parse(Path(agent.control.__path__[0], f"{name}.py").read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module.split(".")[0])
    assert not imported & FORBIDDEN, f"{name} imports {imported & FORBIDDEN}"

"""Structural guarantee: ground truth cannot reach the estimators."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import pkgutil
import typing
from pathlib import Path

import swarmscan.perception as perception
from swarmscan.drones.messages import CameraFrame, Telemetry
from swarmscan.perception.localizer import DroneLocalizer

FORBIDDEN = ("swarmscan.sim", "swarmscan.evaluation", "swarmscan.center")


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def test_no_perception_module_imports_the_simulator_or_evaluation():
    root = Path(perception.__file__).parent
    modules = [m.name for m in pkgutil.iter_modules([str(root)])]
    assert {"localizer", "vo", "kalman", "online_map", "wall_distance", "edges"} <= set(modules)
    for py in root.rglob("*.py"):
        bad = [n for n in _imports(py) if n.startswith(FORBIDDEN)]
        assert not bad, f"{py.name} imports {bad}"
        assert "importlib" not in py.read_text(), f"{py.name} uses importlib (could import anything)"


def test_messages_carry_no_pose():
    for cls in (CameraFrame, Telemetry):
        names = {f.name for f in dataclasses.fields(cls)}
        assert not any(w in n for n in names for w in ("pose", "position", "true", "T_world", "xyz")), names


def test_localizer_entry_points_accept_only_messages():
    hints = typing.get_type_hints(DroneLocalizer.update)
    assert hints["frame"] is CameraFrame
    assert hints["telemetry"] == list[Telemetry]
    params = list(inspect.signature(DroneLocalizer.update).parameters)
    assert params == ["self", "frame", "telemetry"]
    init = list(inspect.signature(DroneLocalizer.__init__).parameters)
    assert init == ["self", "intrinsics", "T_world_cam_start", "config"]

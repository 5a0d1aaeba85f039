"""The package's layers (DESIGN.md section 8, README "Architecture"): each folder imports only the layers below
it, the ROS-free core imports no ROS package, and package.xml declares every ROS package the code imports.

Every import is read from the source (ast), module level and deferred ones alike, relative ones resolved."""
import ast
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "octo_ros"

#: Rank of each layer: a module may import its own layer and the layers of lower rank only.
LAYERS = {
    "octo_ros.kinematics": 0,
    "octo_ros.control": 1,
    "octo_ros.trajectories": 1,
    "octo_ros.metrics": 1,
    "octo_ros.plots": 1,
    "octo_ros.animation": 2,
    "octo_ros.sim": 2,
    "octo_ros.spec": 3,
    "octo_ros.policy": 3,
    "octo_ros.outputs": 4,
    "octo_ros.ros": 5,
    "octo_ros.nodes": 6,
    "octo_ros.recording": 7,
    "octo_ros.launch": 8,
    "octo_ros.cli": 9,
}
#: The highest rank of the ROS-free core.
CORE = 4
#: Top-level modules that are ROS packages (message, service and client libraries).
ROS_PREFIXES = ("rclpy", "rcl_interfaces", "builtin_interfaces", "rosgraph_msgs", "ament_index_python")
ROS_SUFFIXES = ("_msgs", "_srvs", "_interfaces")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path):
    """(line, imported module) of every import in the file, relative ones resolved."""
    mod = _module_name(path)
    package = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            yield node.lineno, target
            for a in node.names:               # ``from octo_ros import settings``: the submodule counts
                yield node.lineno, f"{target}.{a.name}"


def _layer(module: str):
    best = None
    for name in LAYERS:
        if module == name or module.startswith(name + "."):
            if best is None or len(name) > len(best):
                best = name
    return best


SOURCES = sorted(PKG.rglob("*.py"))


def test_every_module_belongs_to_a_layer():
    unplaced = [_module_name(p) for p in SOURCES if _module_name(p) != "octo_ros" and _layer(_module_name(p)) is None]
    assert not unplaced, f"modules outside every layer of test_layers.LAYERS: {unplaced}"


def test_no_layer_imports_a_layer_above_it():
    upward = []
    for path in SOURCES:
        mine = _layer(_module_name(path))
        if mine is None:
            continue
        for line, target in _imports(path):
            theirs = _layer(target)
            if theirs is not None and theirs != mine and LAYERS[theirs] >= LAYERS[mine]:
                upward.append(f"{path.relative_to(ROOT)}:{line} ({mine}) imports {target} ({theirs})")
    assert not upward, "imports that run upward or sideways:\n" + "\n".join(upward)


def test_the_core_imports_no_ros_package():
    found = []
    for path in SOURCES:
        layer = _layer(_module_name(path))
        if layer is None or LAYERS[layer] > CORE:
            continue
        for line, target in _imports(path):
            top = target.split(".")[0]
            if top.startswith(ROS_PREFIXES) or top.endswith(ROS_SUFFIXES):
                found.append(f"{path.relative_to(ROOT)}:{line} imports {target}")
    assert not found, "ROS imports in the ROS-free core:\n" + "\n".join(found)


def _ros_packages_imported():
    out = {}
    for path in SOURCES + sorted((ROOT / "scripts").glob("*.py")):
        for line, target in _imports(path):
            top = target.split(".")[0]
            if top.startswith(ROS_PREFIXES) or top.endswith(ROS_SUFFIXES):
                out.setdefault(top, f"{path.relative_to(ROOT)}:{line}")
    return out


def test_package_xml_declares_every_ros_package_the_code_imports():
    tree = ET.parse(ROOT / "package.xml")
    declared = {e.text.strip() for tag in ("depend", "exec_depend") for e in tree.getroot().iter(tag)}
    imported = _ros_packages_imported()
    missing = {pkg: where for pkg, where in imported.items() if pkg not in declared}
    assert not missing, f"ROS packages imported but not in package.xml <exec_depend>: {missing}"
    ros_declared = {d for d in declared if d.startswith(ROS_PREFIXES) or d.endswith(ROS_SUFFIXES)}
    unused = ros_declared - set(imported)
    assert not unused, f"package.xml declares ROS packages no code imports: {sorted(unused)}"


@pytest.mark.parametrize("module", ["octo_ros.kinematics", "octo_ros.control", "octo_ros.sim", "octo_ros.spec.run",
                                    "octo_ros.policy", "octo_ros.outputs"])
def test_core_modules_import_without_ros(module, tmp_path):
    """The core imports in an interpreter where every ROS package is hidden."""
    import subprocess
    import sys

    block = tmp_path / "sitecustomize.py"
    block.write_text(
        "import importlib.abc, sys\n"
        "class _NoRos(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        f"        top = name.split('.')[0]\n"
        f"        if top.startswith({ROS_PREFIXES!r}) or top.endswith({ROS_SUFFIXES!r}):\n"
        "            raise ImportError('ROS hidden: ' + name)\n"
        "sys.meta_path.insert(0, _NoRos())\n")
    env = {"PYTHONPATH": f"{tmp_path}:{ROOT}", "PATH": "/usr/bin:/bin"}
    proc = subprocess.run([sys.executable, "-c", f"import {module}"], env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]

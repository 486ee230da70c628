"""The package arrows of docs/architecture.md, checked on the source (no import is run).

common at the bottom, then sim, then policy and metrics (side by side), then bringup; no
node imports another package's ``nodes/``; and the modules a user without ROS needs (the
core, the bag io, the metrics) import no ROS package at module level.
"""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

import pytest

from helpers.repo import PACKAGES, ROOT

SRC = ROOT / "src"
ROS_PACKAGES = {
    "rclpy",
    "std_msgs",
    "sensor_msgs",
    "geometry_msgs",
    "diagnostic_msgs",
    "rcl_interfaces",
    "builtin_interfaces",
    "rosgraph_msgs",
    "launch",
    "launch_ros",
    "lifecycle_msgs",
    "trajectory_msgs",
}
# Where a module-level ROS import belongs: the ROS shells and the plumbing they share.
ROS_SHELLS = ("nodes", "ros", "launch")


def drawn_arrows() -> dict[str, set[str]]:
    """The arrows of the mermaid picture in docs/architecture.md: package -> what it imports."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    picture = text.split("```mermaid", 1)[1].split("```", 1)[0]
    ids = dict(re.findall(r"(\w+)\[(multicam_\w+)\]", picture))
    arrows: dict[str, set[str]] = {package: set() for package in PACKAGES}
    for source, target in re.findall(r"(\w+)(?:\[\w+\])?\s*-->\s*(\w+)", picture):
        arrows[ids[source]].add(ids[target])
    return arrows


ALLOWED = drawn_arrows()


def modules() -> list[tuple[str, Path]]:
    return [
        (path.relative_to(SRC).parts[0], path)
        for path in sorted(SRC.glob("multicam_*/**/*.py"))
        if "build" not in path.relative_to(SRC).parts
    ]


@cache
def parsed(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), str(path))


def imports(path: Path) -> list[tuple[str, bool]]:
    """``(module, at module level)`` for every import in ``path``."""
    found = []
    tree = parsed(path)
    top_level = {id(node) for node in tree.body}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names = [node.module]
        else:
            continue
        found += [(name, id(node) in top_level) for name in names]
    return found


def used_arrows() -> dict[str, set[str]]:
    arrows: dict[str, set[str]] = {package: set() for package in PACKAGES}
    for owner, path in modules():
        for name, _ in imports(path):
            root = name.split(".")[0]
            if root.startswith("multicam_") and root != owner:
                arrows[owner].add(root)
    return arrows


def test_the_picture_shows_every_package_and_is_acyclic():
    assert {package for package, _ in modules()} == set(PACKAGES)
    assert ALLOWED["multicam_common"] == set()  # common at the bottom
    assert "multicam_metrics" not in ALLOWED["multicam_policy"]  # side by side
    assert "multicam_policy" not in ALLOWED["multicam_metrics"]
    order = {package: index for index, package in enumerate(PACKAGES)}
    assert all(order[t] < order[s] for s, targets in ALLOWED.items() for t in targets)


def test_every_drawn_arrow_is_used():
    assert used_arrows() == ALLOWED


@pytest.mark.parametrize("package", PACKAGES)
def test_the_arrows_point_one_way(package):
    wrong = [
        f"{path.relative_to(SRC)} imports {name}"
        for owner, path in modules()
        if owner == package
        for name, _ in imports(path)
        if name.split(".")[0].startswith("multicam_")
        and name.split(".")[0] not in ALLOWED[package] | {package}
    ]
    assert not wrong, "\n".join(wrong)


def test_no_node_imports_another_packages_nodes():
    wrong = [
        f"{path.relative_to(SRC)} imports {name}"
        for owner, path in modules()
        if "nodes" in path.parts
        for name, _ in imports(path)
        if ".nodes" in name and name.split(".")[0] != owner
    ]
    assert not wrong, "\n".join(wrong)


def test_the_core_imports_no_ros_package_at_module_level():
    wrong = [
        f"{path.relative_to(SRC)} imports {name}"
        for _, path in modules()
        if not set(ROS_SHELLS) & set(path.relative_to(SRC).parts)
        for name, top_level in imports(path)
        if top_level and name.split(".")[0] in ROS_PACKAGES
    ]
    assert not wrong, "\n".join(wrong)


def test_each_shared_name_has_one_definition():
    shared = (
        "ALGORITHMS",
        "LEARNED_ALGORITHMS",
        "OBSERVATION_KIND",
        "OBSERVATION_KINDS",
        "MODES",
        "TEST_SEED",
        "REWARD_TERMS",
        "REWARD_TOTAL_COLUMN",
        "MM_PER_M",
        "DEFAULT_FPS",
        "NEEDED_TOPICS",
    )
    definitions: dict[str, list[str]] = {name: [] for name in shared}
    for _, path in modules():
        for node in parsed(path).body:
            targets = node.targets if isinstance(node, ast.Assign) else []
            if isinstance(node, ast.AnnAssign):
                targets = [node.target]
            for target in targets:
                if isinstance(target, ast.Name) and target.id in definitions:
                    definitions[target.id].append(str(path.relative_to(SRC)))
    assert all(len(places) == 1 for places in definitions.values()), definitions
    errors = ("ObservationError", "ParameterError", "RunRecord", "ConversionError")
    classes: dict[str, list[str]] = {name: [] for name in errors}
    for _, path in modules():
        for node in ast.walk(parsed(path)):
            if isinstance(node, ast.ClassDef) and node.name in classes:
                classes[node.name].append(str(path.relative_to(SRC)))
    assert all(len(places) == 1 for places in classes.values()), classes

"""Every library module a stage runs is one of its DVC dependencies: otherwise editing it (the
shared types, the skeleton, a schedule) would leave `dvc repro` reusing stale outputs."""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import pytest
import yaml

from ropose.fingerprint import imported_modules, module_file
from scripts.dvc_deps import stage_closure

ROOT = Path(__file__).resolve().parents[2]
STAGES = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]


def library_closure(stage_file: Path) -> set[str]:
    """Repository-relative paths of every ropose module the stage imports, directly or not, with the packages'
    __init__ files that importing them runs (`ropose.fingerprint.import_closure`, which the data stages' resume
    fingerprints hash too), and of the pipeline glue it runs (`scripts.dvc_deps.stage_closure`)."""
    return stage_closure(stage_file)


def _covered(file: str, deps: list[str]) -> bool:
    return any(file == d or file.startswith(d.rstrip("/") + "/") for d in deps)


@pytest.mark.parametrize("name", sorted(STAGES))
def test_a_stage_depends_on_every_library_module_it_imports(name: str) -> None:
    stage = STAGES[name].get("do", STAGES[name])  # a foreach stage's one definition
    stage_file = ROOT / "stages" / f"{stage['cmd'].split()[1].replace('-', '_')}.py"
    assert stage_file.is_file(), f"dvc.yaml stage {name}: no {stage_file}"
    deps = [str(d) for d in stage["deps"]]
    assert stage_file.relative_to(ROOT).as_posix() in deps, f"dvc.yaml stage {name}: deps miss its own stage file"
    missing = sorted(f for f in library_closure(stage_file) if not _covered(f, deps))
    assert not missing, f"dvc.yaml stage {name}: deps miss {missing} (python -m scripts.dvc_deps writes them)"


def test_the_closure_follows_imports_through_the_library() -> None:
    closure = library_closure(ROOT / "stages" / "train_pose.py")
    assert {"ropose/pose/train.py", "ropose/schedules.py", "ropose/structures.py", "ropose/__init__.py"} <= closure
    assert "ropose/sim/recorder.py" not in closure
    assert {"pipeline/params.py", "pipeline/stage.py"} <= closure  # the glue that shapes and runs it counts too


def _library_graph() -> dict[str, set[str]]:
    """ropose module -> the ropose modules it imports (packages count as their __init__)."""
    graph: dict[str, set[str]] = {}
    for file in sorted((ROOT / "ropose").rglob("*.py")):
        parts = file.relative_to(ROOT).with_suffix("").parts
        module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        graph[module] = {m for m in imported_modules(file) if module_file(m) is not None and m != module}
    return graph


def _package(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 2 or (ROOT.joinpath(*parts) / "__init__.py").is_file() else "ropose"


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of the graph, or None."""
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as err:
        return list(err.args[1])
    return None


def test_the_library_has_no_import_cycles() -> None:
    graph = _library_graph()
    cycle = _cycle(graph)
    assert cycle is None, f"import cycle between ropose modules: {' -> '.join(cycle)}"
    packages: dict[str, set[str]] = {}
    for module, imported in graph.items():
        packages.setdefault(_package(module), set()).update(_package(m) for m in imported)
    for package, imported in packages.items():
        imported.discard(package)
    cycle = _cycle(packages)
    assert cycle is None, f"import cycle between ropose packages: {' -> '.join(cycle)}"


@pytest.mark.parametrize("stage_file", sorted((ROOT / "stages").glob("*.py")), ids=lambda p: p.name)
def test_no_stage_imports_another_stage(stage_file: Path) -> None:
    tree = ast.parse(stage_file.read_text())
    found = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module
             and n.module.split(".")[0] == "stages"}
    found |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
              if a.name.split(".")[0] == "stages"}
    assert not found, f"{stage_file.name} imports {sorted(found)}: shared names belong in pipeline/paths.py"


def test_the_cycle_check_finds_a_cycle_through_packages() -> None:
    # pose.train -> metrics -> pose.model -> pose.train, and its package-level shadow
    graph = {"ropose.pose.train": {"ropose.metrics.keypoints"}, "ropose.metrics.keypoints": {"ropose.pose.model"},
             "ropose.pose.model": {"ropose.pose.train"}}
    assert set(_cycle(graph) or []) == set(graph)
    assert _cycle({"ropose.pose": {"ropose.metrics"}, "ropose.metrics": {"ropose.pose"}}) is not None
    assert _cycle({"ropose.pose": {"ropose.metrics"}, "ropose.metrics": set()}) is None

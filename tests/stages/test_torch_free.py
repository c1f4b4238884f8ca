"""The stages that run no network start without torch: importing torch and torchvision costs a new process
~3.5 s (and ~1.5 s more at its exit), paid by every sim, composite and data stage, and by the ci DAG 6 times."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from ropose.fingerprint import module_file

ROOT = Path(__file__).resolve().parents[2]
TORCH_FREE = ("stages.sim", "stages.composite", "stages.crossings", "stages.domain", "stages.shift",
              "stages.shift_gap", "pipeline.params", "pipeline.cli")
# every other stage that opens an MLflow run (stage_run, which sets run.threads) runs torch
WITH_TORCH = tuple(sorted(f"stages.{f.stem}" for f in (ROOT / "stages").glob("*.py")
                          if "stage_run(" in f.read_text(encoding="utf-8") and f"stages.{f.stem}" not in TORCH_FREE))


def test_the_stages_that_run_no_network_do_not_import_torch() -> None:
    code = (f"import sys\nfor m in {TORCH_FREE!r}:\n    __import__(m)\n"
            "print(sorted({'torch', 'torchvision'} & set(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"


def _top_level_imports(file: Path) -> list[str]:
    """Modules imported when ``file`` is imported: statements at module level, not those inside functions."""
    found: list[str] = []
    for node in ast.parse(file.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            found += [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
    return found


def _imports_torch(module: str, seen: set[str]) -> bool:
    if module.split(".")[0] in ("torch", "torchvision"):
        return True
    if module in seen or module.split(".")[0] not in ("ropose", "pipeline", "stages"):
        return False
    seen.add(module)
    parents = [".".join(module.split(".")[:i]) for i in range(1, module.count(".") + 1)]
    file = module_file(module)
    inner = _top_level_imports(file) if file is not None else []
    return any(_imports_torch(m, seen) for m in [*parents, *inner])


def test_the_stages_that_run_torch_load_it_before_their_run_sets_the_threads() -> None:
    # stage_run sets run.threads only where torch is loaded: a stage that imported it later, inside a function,
    # would run on torch's own thread count
    assert [m for m in WITH_TORCH if not _imports_torch(m, set())] == []
    assert [m for m in TORCH_FREE if _imports_torch(m, set())] == []  # the static reading agrees with the run

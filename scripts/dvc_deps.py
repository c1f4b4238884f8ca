"""Rewrite each dvc.yaml stage's `ropose/` and `pipeline/` deps to the modules its stage file imports, directly
or not (`stage_closure`, which `tests/pipeline/test_dvc_deps.py` checks): the library modules, and the pipeline
glue it runs (`pipeline/params.py` shapes the data stages' settings). The library modules the glue imports are
not followed: `pipeline/params.py` validates every stage's settings, so it imports every config class, and
through them a pose edit would make the simulator stale; a package whose every module is needed is listed
as its folder, unless pyproject.toml ships data files in it (ropose/shipped's models, written after a run,
must not make the runs that made them stale). Run after changing imports: `python -m scripts.dvc_deps`."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import yaml

from ropose.fingerprint import import_closure

ROOT = Path(__file__).resolve().parents[1]


def stage_closure(stage_file: Path) -> set[str]:
    """Repository-relative paths of the ropose modules ``stage_file`` imports, directly or through other ropose
    modules, and of the pipeline modules it imports, directly or through other pipeline modules."""
    library = import_closure(stage_file)
    glue = [f for f in import_closure(stage_file, packages=("pipeline",)) if f.is_relative_to(ROOT / "pipeline")]
    return {f.relative_to(ROOT).as_posix() for f in (*library, *glue)}


def data_packages() -> set[str]:
    """Folders of the packages pyproject.toml ships data files in (`tool.setuptools.package-data`)."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    names = config.get("tool", {}).get("setuptools", {}).get("package-data", {})
    return {name.replace(".", "/") for name in names}


def compressed(files: set[str]) -> list[str]:
    out: set[str] = set(files)
    folders = {p for f in files for p in Path(f).parents if p.as_posix().startswith("ropose/")}
    for pkg in sorted(folders, key=lambda p: len(p.parts)):
        members = {f.relative_to(ROOT).as_posix() for f in (ROOT / pkg).rglob("*.py")}
        if members <= files and pkg.as_posix() != "ropose" and pkg.as_posix() not in data_packages():
            out = (out - members) | {pkg.as_posix()}
    # a folder inside a listed folder is covered by it
    return sorted(d for d in out if not any(d != o and d.startswith(o + "/") for o in out))


def main() -> None:
    path = ROOT / "dvc.yaml"
    text = path.read_text()
    stages = yaml.safe_load(text)["stages"]
    for name, stage in stages.items():
        stage = stage.get("do", stage)  # a foreach stage's one definition
        stage_file = ROOT / "stages" / f"{stage['cmd'].split()[1].replace('-', '_')}.py"
        deps = compressed(stage_closure(stage_file))
        block = re.search(rf"\n  {re.escape(name)}:\n(.*?)(?=\n  \w[\w@-]*:\n|\Z)", text, re.S)
        assert block is not None, name
        body = block.group(1)
        lines = body.split("\n")
        idx = [i for i, line in enumerate(lines) if re.match(r"\s+- (ropose|pipeline)/", line)]
        indent = re.match(r"(\s+)- ", lines[idx[0]]).group(1)  # type: ignore[union-attr]
        new = lines[: idx[0]] + [f"{indent}- {d}" for d in deps] + lines[idx[-1] + 1 :]
        text = text.replace(body, "\n".join(new), 1)
    path.write_text(text)


if __name__ == "__main__":
    main()

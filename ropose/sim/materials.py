"""The robot's own mesh materials, which pybullet's Collada import drops (every link renders white): each
visual `.dae` of the URDF split into one OBJ per material (pycollada), and the URDF rewritten with one
`<visual>` per material carrying its diffuse colour. The links, joints and so the keypoints stay as they were;
only the visuals multiply, so each material can be coloured on its own (`changeVisualShape(shapeIndex=...)`).
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
import uuid
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ropose.errors import RoposeError
from ropose.sim.robots import RobotSpec, _cached_urdf, resolved_urdf

RGBA = tuple[float, float, float, float]
_VISUAL = re.compile(r"<visual>(?P<body>.*?)</visual>", re.S)
_MESH = re.compile(r'<mesh\s+filename="(?P<file>[^"]+\.dae)"(?P<rest>[^/]*)/>')


@dataclass(frozen=True)
class MaterialMesh:
    """One material's triangles of a mesh, as an OBJ file, and its diffuse colour."""

    obj: Path
    rgba: RGBA


def split_collada(dae: Path, cache_dir: Path | None = None) -> list[MaterialMesh]:
    """``dae``'s triangles grouped by material, in the mesh's own frame and units (scene-graph transforms and
    `unit` applied, as pybullet's importer does), each group written once as an OBJ."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PendingDeprecationWarning)  # pycollada builds numpy matrices
        return _split_collada(dae, cache_dir)


def _split_collada(dae: Path, cache_dir: Path | None) -> list[MaterialMesh]:
    import collada  # pycollada: only this look needs it

    key = hashlib.sha256(f"{dae.resolve()}:{dae.stat().st_size}:{dae.stat().st_mtime_ns}".encode()).hexdigest()[:12]
    folder = (cache_dir or Path(tempfile.gettempdir()) / "ropose-materials") / f"{dae.stem}-{key}"
    try:
        mesh = collada.Collada(str(dae), ignore=[collada.common.DaeUnsupportedError,
                                                 collada.common.DaeBrokenRefError])
    except Exception as err:  # pycollada raises many kinds; all mean the file cannot be read as Collada
        raise RoposeError(f"{dae}: not a readable Collada mesh ({err})") from err
    unit = float(mesh.assetInfo.unitmeter or 1.0)
    groups: dict[str, tuple[list[np.ndarray], RGBA]] = {}
    for bound in mesh.scene.objects("geometry"):
        for prim in bound.primitives():
            if hasattr(prim, "triangleset"):  # polylists and polygons: as triangles
                prim = prim.triangleset()
            if not isinstance(prim, collada.triangleset.BoundTriangleSet) or prim.material is None:
                continue
            tris = prim.vertex[prim.vertex_index] * unit  # (T, 3, 3)
            diffuse = prim.material.effect.diffuse
            rgba: RGBA = tuple(float(c) for c in diffuse) if isinstance(diffuse, tuple) else (0.7, 0.7, 0.7, 1.0)
            groups.setdefault(prim.material.id, ([], rgba))[0].append(tris)
    out = []
    for i, (name, (parts, rgba)) in enumerate(sorted(groups.items())):
        path = folder / f"{i:02d}-{re.sub(r'[^A-Za-z0-9_-]', '_', name)}.obj"
        if not path.is_file():
            _write_obj(path, np.concatenate(parts))
        out.append(MaterialMesh(path, rgba))
    if not out:
        raise RoposeError(f"{dae}: no triangles with a material")
    return out


def _write_obj(path: Path, tris: np.ndarray) -> None:
    """Triangles (T, 3, 3) as an OBJ, written atomically (workers race for the cache)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    verts = "\n".join(f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in tris.reshape(-1, 3))
    faces = "\n".join(f"f {3 * t + 1} {3 * t + 2} {3 * t + 3}" for t in range(len(tris)))
    tmp = path.with_suffix(f".{os.getpid()}.{uuid.uuid4().hex}.tmp")
    tmp.write_text(verts + "\n" + faces + "\n", encoding="utf-8")
    tmp.replace(path)


def material_urdf(spec: RobotSpec, cache_dir: Path | None = None) -> Path:
    """The spec's URDF with every Collada visual replaced by one visual per material (its colour in the
    URDF's `<material>`), cached by content."""
    text = resolved_urdf(spec, cache_dir).read_text(encoding="utf-8")

    def visual(match: re.Match[str]) -> str:
        body = match.group("body")
        mesh = _MESH.search(body)
        if mesh is None:
            return match.group(0)
        origin = re.search(r"<origin[^>]*/>", body)
        parts = []
        for i, m in enumerate(split_collada(Path(mesh.group("file")))):
            colour = " ".join(f"{c:.4f}" for c in m.rgba)
            parts.append(f"<visual>{origin.group(0) if origin else ''}<geometry><mesh filename=\"{m.obj}\""
                         f"{mesh.group('rest')}/></geometry><material name=\"{spec.name}_{m.obj.stem}_{i}\">"
                         f"<color rgba=\"{colour}\"/></material></visual>")
        return "\n    ".join(parts)

    return _cached_urdf(_VISUAL.sub(visual, text), f"{spec.name}-materials", cache_dir)

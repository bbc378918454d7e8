"""The files an MJCF model reads: the main file, its ``<include>`` files and the assets it loads.

A sweep keys its records on their content (:mod:`fts_mj.studies.inputs`) and a sweep's worker
keys its kept compiled scenes on their sizes and modification times
(:func:`fts_mj.model.scene.scene_inputs`): both need the same list."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

_ASSET_TAGS = {"mesh": "meshdir", "texture": "texturedir", "hfield": "meshdir", "skin": "meshdir"}


def mjcf_files(path: Path) -> list[Path]:
    """The MJCF file ``path`` and every file it reads: its ``<include>`` files (recursively,
    relative to the main file's folder, as MuJoCo resolves them) and the ``file`` of its
    meshes, textures, height fields and skins (under ``<compiler meshdir/texturedir/assetdir>``)."""
    path = Path(path)
    root_dir = path.parent
    seen: list[Path] = []
    dirs = {"meshdir": None, "texturedir": None, "assetdir": None}

    def walk(f: Path) -> None:
        if f in seen or not f.is_file():
            return
        seen.append(f)
        try:
            tree = ET.parse(f)
        except (ET.ParseError, OSError):
            return  # the run refuses it, with MuJoCo's words
        for el in tree.iter():
            if el.tag == "compiler":
                for k in dirs:
                    if el.get(k) is not None:
                        dirs[k] = el.get(k)
        for el in tree.iter():
            name = el.get("file")
            if name is None:
                continue
            if el.tag == "include":
                walk(root_dir / name)
            elif el.tag in _ASSET_TAGS:
                sub = dirs[_ASSET_TAGS[el.tag]] or dirs["assetdir"] or ""
                asset = root_dir / sub / name
                if asset.is_file() and asset not in seen:
                    seen.append(asset)

    walk(path)
    return seen

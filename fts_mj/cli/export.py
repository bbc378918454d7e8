"""fts-mj export-model: the composed scene of a scenario as one MJCF file."""
from __future__ import annotations

from pathlib import Path

from fts_mj.cli import add_scenario_args, scenario_from_args


def add_parser(sub, name):
    """The `fts-mj export-model` subcommand's arguments."""
    p = sub.add_parser(name, help="write the composed scene of a scenario as one MJCF file")
    add_scenario_args(p)
    p.add_argument("--out", required=True, help="output .xml file")
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    import mujoco

    from fts_mj.atomic import check_replaceable, write_text
    from fts_mj.errors import ModelError
    from fts_mj.model.scene import compose

    out = Path(args.out)
    if args.out.endswith(("/", "\\")) or (out.is_dir() and not out.is_symlink()):
        raise ModelError(f"--out {args.out!r} is a folder; give a file name, e.g. {str(out / 'scene.xml')!r}")
    check_replaceable(out)  # a link, FIFO or device: refused before the scene is built
    scenario = scenario_from_args(args)
    root = compose(scenario)
    if root.get_assets():  # mesh arms (the Jaco): the XML and its mesh files, side by side
        return _export_with_assets(root, out, scenario)
    xml = root.to_xml_string()
    try:  # the file must load on its own, as it would in MuJoCo's viewer
        mujoco.MjModel.from_xml_string(xml)
    except Exception as exc:  # pragma: no cover - compose already compiled in tests
        raise ModelError(f"the exported scene does not compile: {exc}") from None
    write_text(args.out, xml)
    print(f"wrote {args.out} ({scenario.network.n_agents} arms)")
    return 0


def _export_with_assets(root, out, scenario) -> int:
    """Write the scene and the files it references (meshes) into ``out``'s folder, and check
    that MuJoCo loads the written file on its own."""
    import mujoco

    from fts_mj.atomic import check_replaceable, write_bytes, write_text
    from fts_mj.errors import ModelError

    folder = out.parent if str(out.parent) else Path(".")
    assets = root.get_assets()  # {file name: bytes}, what mjcf.export_with_assets writes
    for name in [*assets, out.name]:  # every file checked before the first is written
        check_replaceable(folder / name)
    for name, data in assets.items():
        write_bytes(folder / name, data if isinstance(data, bytes) else str(data).encode())
    write_text(out, root.to_xml_string())
    try:
        mujoco.MjModel.from_xml_path(str(out))
    except Exception as exc:  # pragma: no cover - compose already compiled in tests
        raise ModelError(f"the exported scene does not compile: {exc}") from None
    print(f"wrote {out} ({scenario.network.n_agents} arms) and {len(root.get_assets())} asset files beside it")
    return 0

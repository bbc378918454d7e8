"""fts-mj export-model: the composed scene of a scenario as one MJCF file."""
from __future__ import annotations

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

    from fts_mj.atomic import write_text
    from fts_mj.errors import ModelError
    from fts_mj.model.scene import compose

    from pathlib import Path

    out = Path(args.out)
    if out.is_dir() or args.out.endswith(("/", "\\")):
        raise ModelError(f"--out {args.out!r} is a folder; give a file name, e.g. {str(out / 'scene.xml')!r}")
    scenario = scenario_from_args(args)
    xml = compose(scenario).to_xml_string()
    try:  # the file must load on its own, as it would in MuJoCo's viewer
        mujoco.MjModel.from_xml_string(xml)
    except Exception as exc:  # pragma: no cover - compose already compiled in tests
        raise ModelError(f"the exported scene does not compile: {exc}") from None
    write_text(args.out, xml)
    print(f"wrote {args.out} ({scenario.network.n_agents} arms)")
    return 0

"""The ``damper-casadi`` command line.

Every subcommand prints a human-readable result, or with ``--json`` a JSON object on
standard output. Bad input gives one line on standard error and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys

from damper_casadi import __version__
from damper_casadi.errors import DamperCasadiError

EXIT_BAD_INPUT = 2


def _cmd_models(args) -> int:
    from damper_casadi import catalog

    models = []
    for name in catalog.model_names():
        mod = catalog.model_module(name)
        top = mod.build()
        models.append(
            {
                "name": name,
                "description": mod.DESCRIPTION,
                "coordinates": [c.name for c in top.coordinates],
                "inputs": [i.name for i in top.inputs],
                "options": {k: v for k, v in catalog.model_options(name).items()},
            }
        )
    sets = []
    for s in catalog.parameter_set_names():
        import tomllib

        meta = tomllib.loads(catalog.parameter_set_path(s).read_text()).get("set", {})
        sets.append(
            {
                "name": s,
                "convention": meta.get("convention", "si"),
                "description": meta.get("description", ""),
                "path": str(catalog.parameter_set_path(s)),
            }
        )
    if args.json:
        print(json.dumps({"models": models, "parameter_sets": sets, "default_parameter_set": catalog.DEFAULT_PARAMS}, indent=2))
        return 0
    print("Models:")
    for m in models:
        print(f"  {m['name']:<18} {m['description']}")
        print(f"  {'':<18} coordinates: {', '.join(m['coordinates'])}")
        print(f"  {'':<18} inputs: {', '.join(m['inputs'])}")
        print(f"  {'':<18} options: {', '.join(f'{k}={v!r}' for k, v in m['options'].items())}")
    print("\nParameter sets (--params NAME, or a path to your own TOML):")
    for s in sets:
        default = "  (default)" if s["name"] == catalog.DEFAULT_PARAMS else ""
        print(f"  {s['name']:<18} [{s['convention']}] {s['description']}{default}")
    return 0


def _parse_options(pairs: list[str] | None) -> dict:
    """``--option key=value`` pairs; true/false become booleans."""
    opts: dict = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise DamperCasadiError(f"--option {pair!r}: expected KEY=VALUE, e.g. damper=knee or inerters=false")
        k, v = pair.split("=", 1)
        low = v.strip().lower()
        opts[k.strip()] = True if low == "true" else False if low == "false" else v.strip()
    return opts


def _cmd_modes(args) -> int:
    from damper_casadi.catalog import Model

    model = Model.load(args.model, params=args.params, **_parse_options(args.option))
    result = model.modes()
    if args.json:
        out = {
            "model": args.model,
            "params": model.parameters.name,
            "convention": model.parameters.convention,
            "units_consistent": model.parameters.is_si,
            "options": model.options,
            "coordinates": [c.name for c in model.topology.coordinates],
            "modes": result.to_list(),
        }
        print(json.dumps(out, indent=2))
        return 0
    print(f"Undamped modes of {args.model} with parameter set '{model.parameters.name}' "
          f"({model.parameters.convention}):")
    print(result.format_table())
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="damper-casadi",
        description="Symbolic suspension models, CasADi dynamics and optimal dampers (after Robinson 2009).",
    )
    p.add_argument("--version", action="version", version=f"damper-casadi {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    sp_models = sub.add_parser("models", help="list the bundled models and parameter sets")
    sp_models.add_argument("--json", action="store_true", help="print JSON")
    sp_models.set_defaults(func=_cmd_models)

    sp_modes = sub.add_parser(
        "modes", help="undamped natural frequencies and mode shapes of a model (thesis section 4.6)"
    )
    sp_modes.add_argument("model", help="model name (see 'damper-casadi models')")
    sp_modes.add_argument(
        "--params", default="unm_fsae_2007", metavar="NAME_OR_PATH",
        help="parameter set name or TOML path (default: unm_fsae_2007)",
    )
    sp_modes.add_argument(
        "--option", action="append", metavar="KEY=VALUE",
        help="model build option, repeatable (e.g. inerters=false, exact_angles=true)",
    )
    sp_modes.add_argument("--json", action="store_true", help="print JSON")
    sp_modes.set_defaults(func=_cmd_modes)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except DamperCasadiError as e:
        msg = str(e).replace("\n", " ")
        print(f"damper-casadi: error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("damper-casadi: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

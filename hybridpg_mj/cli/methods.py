"""``hybridpg methods [--json]``: the registered search methods and their settings;
``hybridpg methods --check NAME``: whether a method keeps the protocol
(:func:`~hybridpg_mj.experiments.check.check_method`)."""

from __future__ import annotations

import argparse
import dataclasses

from hybridpg_mj.cli import flags


def register(sub, name: str, help: str) -> None:
    p = sub.add_parser(name, help=help, description=help, formatter_class=flags.HelpFormatter)
    flags.add_json_flag(p, "text, a line per method and one per setting")
    p.add_argument("--check", metavar="METHOD", default=None,
                   help="run METHOD (a registered name, or the 'module:attr' of a "
                        "MethodSpec) on a small task twice and list every way it breaks "
                        "the protocol (exit status 3 if any; default: list the methods)")
    p.set_defaults(func=cmd_methods)


def describe(name: str) -> dict:
    """A method's entry: where it comes from, whether it can run, its settings."""
    from hybridpg_mj import methods
    from hybridpg_mj.config import field_docs, to_dict
    from hybridpg_mj.errors import InputError

    target, source = methods.registry()[name]
    try:
        spec = methods.load(name)
        default = spec.settings()
    except InputError as err:  # a plug-in that does not load: listed as broken, no more
        return {"help": "", "source": source, "entry_point": target, "available": False,
                "broken": " ".join(str(err).split()), "install": None}
    docs = field_docs(spec.settings_type)
    values = to_dict(default)
    return {"help": spec.help, "source": source, "entry_point": target,
            "available": bool(spec.available()), "broken": None,
            "install": f"pip install 'hybridpg_mj[{spec.requires}]'" if spec.requires else None,
            "vectorised": spec.batched is not None, "uses_env": spec.uses_env,
            "presets": sorted({"default", *spec.presets}),
            "settings": {f.name: {"default": values[f.name], "doc": docs.get(f.name, "")}
                         for f in dataclasses.fields(spec.settings_type)}}


def cmd_methods(args: argparse.Namespace) -> int:
    from hybridpg_mj import methods
    from hybridpg_mj.jsonio import dumps

    if args.check is not None:
        return cmd_check(args.check, args.json)
    listing = {name: describe(name) for name in methods.registry()}
    if args.json:
        print(dumps(listing))
        return 0
    for name, d in listing.items():
        if d["broken"]:
            print(f"{name:<16} BROKEN: {d['broken']}")
            continue
        state = "" if d["available"] else f"  (not installed: {d['install']})"
        print(f"{name:<16} {d['help']}{state}")
        print(f"{'':<16} {d['source']}: {d['entry_point']}; presets: {', '.join(d['presets'])}")
        for key, s in d["settings"].items():
            print(f"{'':<18} {key} = {dumps(s['default'])}  {s['doc']}")
    return 0


def cmd_check(name: str, as_json: bool) -> int:
    """``--check``: a built-in runs in this process, a plug-in or a ``module:attr`` as the
    leaderboard runs plug-ins (isolated)."""
    from hybridpg_mj import methods
    from hybridpg_mj.errors import InputError
    from hybridpg_mj.experiments.check import check_method
    from hybridpg_mj.jsonio import dumps
    from hybridpg_mj.methods.isolate import is_plug_in

    if ":" in name:
        what = name
    elif name in methods.registry():
        what = methods.registry()[name][0] if is_plug_in(name) else methods.load(name)
    else:
        raise InputError(f"--check: no method {name!r} (hybridpg methods lists them; or give "
                         f"'module:attr')")
    problems = check_method(what)
    if as_json:
        print(dumps({"method": name, "ok": not problems, "problems": problems}))
    else:
        print(f"{name}: keeps the protocol" if not problems else
              "\n".join([f"{name}: {len(problems)} problem(s)", *problems]))
    return 3 if problems else 0

"""``tt3000 list``: the registered controllers, the built-in scenarios and the suite's groups."""

from __future__ import annotations

import argparse
from typing import Any

from tt3000.runner.cli.common import examples, raw

WHAT = ("controllers", "scenarios", "suite")


def register(sub: Any) -> None:
    ls = sub.add_parser(
        "list", help="list controllers, built-in scenarios and the suite's groups",
        description="List the controllers, the built-in scenarios and the suite's groups.\n\n"
                    "Controllers are built in or installed plug-ins (entry-point group tt3000.controllers), each with "
                    "its\norigin; the suite's groups are what sweep and tune accept as suite:GROUP.",
        epilog=examples("tt3000 list", "tt3000 list suite          # the groups and their members"),
        **raw())
    ls.add_argument("what", nargs="*", metavar="WHAT",
                    help="controllers, scenarios and/or suite (or groups, the same) (default: controllers and scenarios)")
    ls.add_argument("--names", action="store_true", help="names only, one a line (suite: the selectors suite, suite:GROUP)")
    ls.set_defaults(func=cmd_list)


def _bounded_import(what: str, load: Any) -> Any:
    """A plug-in's import in this process, under the load allowance and the hang limit (docs/limits.md):
    one that loops or sleeps is listed as broken, naming the limit, and the others are listed."""
    from tt3000.runner.config.errors import RegistryError
    from tt3000.runner.sim.limits import Stopped, bounded

    try:
        return bounded(what, load)
    except Stopped as exc:
        raise RegistryError(exc.message) from None


def cmd_list(args: argparse.Namespace) -> int:
    from tt3000.runner.config import registry

    args.what = ["suite" if w == "groups" else w for w in args.what]  # "groups": the README's older word
    for w in args.what:
        if w not in WHAT:
            from tt3000.runner.config.errors import InputError
            from tt3000.runner.config.suggest import did_you_mean

            raise InputError(f"list {w!r}: not something to list{did_you_mean(w, WHAT)}; choose from {', '.join(WHAT)}")
    what = list(dict.fromkeys(args.what)) or ["controllers", "scenarios"]
    if args.names and what == ["controllers"]:  # completion asks at every TAB: no plug-in imported
        print("\n".join(registry.names()))
        return 0
    from tt3000.runner.config.scenario import builtin_names, load_scenario

    entries = registry.discover(load=_bounded_import) if "controllers" in what else {}
    width = max((len(n) for n in entries), default=4)
    for part in what:
        if part == "controllers":
            if args.names:
                print("\n".join(entries))
                continue
            print("controllers (entry-point group tt3000.controllers):")
            for name, e in entries.items():
                print(f"  {name:{width}}  {e.origin:24}  {e.description}")
        elif part == "scenarios":
            if args.names:
                print("\n".join(builtin_names()))
                continue
            print("scenarios (built-in):")
            for name in builtin_names():
                print(f"  {name:{width}}  {load_scenario(name).description}")
        else:
            from tt3000.runner.config.suite import GROUPS, MEMBERS

            if args.names:
                print("\n".join(["suite", *(f"suite:{g}" for g in GROUPS)]))
                continue
            print(f"suite groups (sweep and tune: --scenario suite or suite:GROUP; {len(MEMBERS)} members):")
            gw = max(len(g) for g in GROUPS)
            for g, doc in GROUPS.items():
                members = [m.name for m in MEMBERS if m.group == g]
                print(f"  suite:{g:{gw}}  {doc}")
                print(f"  {'':{gw + 6}}  {', '.join(members)}")
    if not args.names and not args.what:
        print("suite groups: tt3000 list suite")
    return 0

"""octofuse datasets: the dataloaders, what each reads and what it needs."""

from __future__ import annotations

import json

FLAGS = {"scanner": "laser"}  # dataloader keyword -> convert flag, where they differ


def add_parser(sub) -> None:
    d = sub.add_parser("datasets", help="the dataloaders convert recognises",
                       description="List the dataloaders (input kinds) octofuse reads, in the "
                                   "order convert tries them, with what each needs.")
    d.add_argument("--json", action="store_true", help="print the list as JSON")
    d.set_defaults(run=run)


def run(args) -> int:
    from octofuse.datasets import dataloaders

    loaders = dataloaders()
    if args.json:
        print(json.dumps([{"name": d.name, "reads": d.summary, "needs": d.needs,
                           "options": list(d.options)} for d in loaders.values()], indent=2))
        return 0
    width = max(len(n) for n in loaders)
    for d in loaders.values():
        print(f"{d.name:<{width}}  {d.summary}")
        print(f"{'':<{width}}  needs: {d.needs}")
        if d.options:
            flags = ("--" + FLAGS.get(o, o).replace("_", "-") for o in d.options)
            print(f"{'':<{width}}  options: {', '.join(flags)}")
    return 0

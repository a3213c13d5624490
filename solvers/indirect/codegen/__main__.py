"""``python -m solvers.indirect.codegen``: build compiled functions into the cache, or say what
it holds.

* ``--warm``: the common shooting structures -- the default vehicle with 1, 0 and 2 obstacles
  (in that order: the paper's case 1 first) on the default shooting grid, in still water and
  (``--currents``) in a current uniform in space -- each loaded from the cache directory or
  built there, waiting for gcc (image builds); with ``--background`` their builds are started
  detached and the command returns at once (``make serve``). One line per structure.
* ``--status``: what the cache directory holds (compiled, queued, compiling, failed), as JSON.
* ``build [--dir DIR] KEY...``: the build of keys already asked for (started by the cache
  itself, see :mod:`solvers.indirect.codegen.build`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from solvers.indirect.codegen import build  # the build process imports nothing heavier
from solvers.indirect.codegen.layout import Layout, cache_dir

#: The order of the common structures: the paper's case 1 (one obstacle) first.
WARM_ORDER = (1, 0, 2)


def main(argv: list[str] | None = None) -> int:
    args_in = sys.argv[1:] if argv is None else argv
    if args_in[:1] == ["build"]:
        return build.main(args_in[1:])
    parser = argparse.ArgumentParser(prog="python -m solvers.indirect.codegen", description=__doc__)
    parser.add_argument("--warm", action="store_true", help="build the common structures")
    parser.add_argument("--obstacles", type=int, default=2, help="up to this many (default 2)")
    parser.add_argument(
        "--currents", action="store_true", help="also in a uniform current (its numbers inputs)"
    )
    parser.add_argument(
        "--background", action="store_true", help="start the builds detached, do not wait"
    )
    parser.add_argument("--status", action="store_true", help="what the cache holds (JSON)")
    args = parser.parse_args(args_in)
    from solvers.indirect.codegen.cache import enabled

    if args.status:
        print(json.dumps(Layout(cache_dir()).report(), indent=1))
        return 0
    if not args.warm:
        parser.print_help()
        return 2
    if not enabled():
        print("code generation is off (no C compiler or AUVPLAN_CODEGEN=off): nothing to do")
        return 0
    return warm(args.obstacles, currents=args.currents, background=args.background)


def warm(obstacles: int, *, currents: bool, background: bool) -> int:
    """Build (or start building) the common structures; prints one line per structure."""
    from solvers.indirect.prepare import prebuild
    from solvers.model.current import UNIFORM, CurrentStructure

    print(f"cache: {cache_dir()}")
    waters: list[CurrentStructure] = [None, UNIFORM] if currents else [None]
    order = [m for m in WARM_ORDER if m <= obstacles] + list(range(3, obstacles + 1))
    failed = False
    for water in waters:
        where = "still water" if water is None else "a uniform current"
        for m in order:
            t0 = time.perf_counter()
            ok = prebuild([m], wait=not background, current=water)[m]
            if background:
                verdict = "compiled" if ok else "build started (or running)"
            else:
                verdict = "compiled" if ok else "FAILED"
                failed = failed or not ok
            print(f"{m} obstacle(s), {where}: {verdict} in {time.perf_counter() - t0:.1f} s")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

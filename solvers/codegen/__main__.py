"""``python -m solvers.codegen --warm``: compile the common shooting structures into the cache.

For image builds and start-up scripts: the default vehicle with 0, 1 and 2 obstacles on the
default shooting grid (as the examples use), in still water and (``--currents``) in a current
uniform in space, each loaded from the cache directory or compiled there (waiting for gcc).
Prints one line per structure.
"""

from __future__ import annotations

import argparse
import sys
import time

from solvers.codegen.cache import cache_dir, enabled
from solvers.current import UNIFORM, CurrentStructure
from solvers.indirect import prebuild


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m solvers.codegen", description=__doc__)
    parser.add_argument("--warm", action="store_true", help="build the common structures")
    parser.add_argument("--obstacles", type=int, default=2, help="up to this many (default 2)")
    parser.add_argument(
        "--currents", action="store_true", help="also in a uniform current (its numbers inputs)"
    )
    args = parser.parse_args(argv)
    if not args.warm:
        parser.print_help()
        return 2
    if not enabled():
        print("code generation is off (no C compiler or AUVPLAN_CODEGEN=off): nothing to do")
        return 0
    print(f"cache: {cache_dir()}")
    waters: list[CurrentStructure] = [None, UNIFORM] if args.currents else [None]
    for water in waters:
        where = "still water" if water is None else "a uniform current"
        for m in range(args.obstacles + 1):
            t0 = time.perf_counter()
            ok = prebuild([m], wait=True, current=water)[m]
            verdict = "compiled" if ok else "FAILED"
            print(f"{m} obstacle(s), {where}: {verdict} in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``python -m solvers.codegen --warm``: compile the common shooting structures into the cache.

For image builds and start-up scripts: the default vehicle with 0, 1 and 2 obstacles on the
default shooting grid (as the examples use), each loaded from the cache directory or compiled
there (waiting for gcc). Prints one line per structure.
"""

from __future__ import annotations

import argparse
import sys
import time

from solvers.codegen.cache import cache_dir, enabled
from solvers.indirect import prebuild


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m solvers.codegen", description=__doc__)
    parser.add_argument("--warm", action="store_true", help="build the common structures")
    parser.add_argument("--obstacles", type=int, default=2, help="up to this many (default 2)")
    args = parser.parse_args(argv)
    if not args.warm:
        parser.print_help()
        return 2
    if not enabled():
        print("code generation is off (no C compiler or AUVPLAN_CODEGEN=off): nothing to do")
        return 0
    print(f"cache: {cache_dir()}")
    for m in range(args.obstacles + 1):
        t0 = time.perf_counter()
        ok = prebuild([m], wait=True)[m]
        print(
            f"{m} obstacle(s): {'compiled' if ok else 'FAILED'} in {time.perf_counter() - t0:.1f} s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

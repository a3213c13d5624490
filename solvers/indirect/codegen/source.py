"""``python -m solvers.indirect.codegen.source RECIPE OUT.c``: write the C source of a set of
functions.

Run by :class:`solvers.indirect.codegen.cache.CompiledCache` in a child process, so that generating
the source (about a second of CasADi work for the shooting Jacobian, holding the GIL) never
stalls the process that serves requests. RECIPE is JSON ``{"module": ..., "function": ...,
"args": [...]}``: ``module.function(*args)`` returns the list of functions to generate.
"""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import casadi as ca


def generate(recipe: dict[str, object], out: Path) -> None:
    """Build the recipe's functions and write their C source to ``out``."""
    module = importlib.import_module(str(recipe["module"]))
    args = recipe.get("args", [])
    functions = getattr(module, str(recipe["function"]))(*(args if isinstance(args, list) else []))
    cg = ca.CodeGenerator(out.name, {"with_header": False})
    for f in functions:
        cg.add(f)
    out.write_text(str(cg.dump()))


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    generate(json.loads(argv[0]), Path(argv[1]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

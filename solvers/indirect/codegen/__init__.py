"""Code-generated C for CasADi functions, compiled once per structure and kept on disk.

* :mod:`.cache` -- :class:`CompiledCache`: the compiled library of a set of functions, keyed by
  their structure and the CasADi version, loaded when it is on disk and checked before it is
  trusted, otherwise asked for (no caller waits for the compiler);
* :mod:`.build` -- the one build of a key: a detached process that holds the key's lock for its
  whole life, runs niced in a bounded number of compile slots, and installs its own result;
* :mod:`.layout` -- the cache directory's files and locks, and what it holds now (``/health``);
* :mod:`.source` -- the child process that writes a set's C source (from a recipe that
  rebuilds the functions), so the serving process never spends the generation's time;
* ``python -m solvers.indirect.codegen --warm`` -- build the common structures ahead (e.g. at image
  build; ``--background`` at ``make serve``), see :mod:`.__main__`.
"""

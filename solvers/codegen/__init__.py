"""Code-generated C for CasADi functions, compiled once per structure and kept on disk.

* :mod:`.cache` -- :class:`CompiledCache`: the compiled library of a set of functions, keyed by
  their structure and the CasADi version, built in a background thread (no caller waits for
  the compiler), written atomically, checked before it is trusted;
* :mod:`.source` -- the child process that writes a set's C source (from a recipe that
  rebuilds the functions), so the serving process never spends the generation's time;
* ``python -m solvers.codegen --warm`` -- build the common structures ahead (e.g. at image
  build), see :mod:`.__main__`.
"""

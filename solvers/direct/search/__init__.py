"""The multi-start collocation search, in stages (the entry point is
:func:`solvers.direct.planner.plan_collocation`).

* :mod:`solvers.direct.search.options`: what a plan is asked (:class:`PlanOptions`) and returns
  (:class:`PlanResult`).
* :mod:`solvers.direct.search.guesses`: the initial guesses and the homotopy class of a path.
* :mod:`solvers.direct.search.solve`: one IPOPT run on a mesh within the budget; a converged run is
  a :class:`Candidate`.
* :mod:`solvers.direct.search.refine`: verify a candidate, refine and re-solve where a check fails.
* :mod:`solvers.direct.search.assessment`: the verdict (status, energy figures, diagnostics).
* :mod:`solvers.direct.search.memory`: what a process remembers between plans (exact repeats, the
  solutions of a scenario).
* :mod:`solvers.direct.search.stages`: :class:`MultiStart`, one method per stage: screen -> solve ->
  verify and refine -> choose.
"""

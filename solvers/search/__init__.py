"""The multi-start collocation search, in stages (the entry point is
:func:`solvers.planner.plan_collocation`).

* :mod:`solvers.search.options`: what a plan is asked (:class:`PlanOptions`) and returns
  (:class:`PlanResult`).
* :mod:`solvers.search.guesses`: the initial guesses and the homotopy class of a path.
* :mod:`solvers.search.solve`: one IPOPT run on a mesh within the budget; a converged run is a
  :class:`Candidate`.
* :mod:`solvers.search.refine`: verify a candidate, refine and re-solve where a check fails.
* :mod:`solvers.search.assessment`: the verdict (status, energy figures, diagnostics).
* :mod:`solvers.search.memory`: what a process remembers between plans (exact repeats, the
  solutions of a scenario).
* :mod:`solvers.search.stages`: :class:`MultiStart`, one method per stage: screen -> solve ->
  verify and refine -> choose.
"""

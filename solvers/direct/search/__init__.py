"""The multi-start collocation search, in stages (the entry point is
:func:`solvers.direct.planner.plan_collocation`).

* :mod:`solvers.direct.search.options`: what a plan is asked (:class:`PlanOptions`; it returns a
  :class:`solvers.result.PlanResult`).
* :mod:`solvers.direct.search.guesses`: the initial guesses and the homotopy class of a path.
* :mod:`solvers.direct.search.solve`: one IPOPT run on a mesh within the budget; a converged run is
  a :class:`Candidate`.
* :mod:`solvers.direct.search.refine`: verify a candidate, refine and re-solve where a check fails.
* the verdict (status, energy figures, diagnostics) is :func:`solvers.certify.assessment.assess`,
  shared with the indirect method and method ics; the initial paths are
  :class:`solvers.direct.search.guesses.Guess`.
* :mod:`solvers.direct.search.memory`: what a process remembers between plans (exact repeats, the
  solutions of a scenario).
* :mod:`solvers.direct.search.stages`: :class:`MultiStart`, one method per stage: screen -> solve ->
  verify and refine -> choose.
"""

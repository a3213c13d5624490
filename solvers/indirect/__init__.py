"""The indirect method: the paper's Pontryagin BVP (:mod:`.method`) by multiple shooting
(:mod:`.shooting`) and Newton (:mod:`.newton`), its functions compiled once per structure
(:mod:`.codegen`). Nothing is imported here: ``python -m solvers.indirect.codegen build``
starts light."""

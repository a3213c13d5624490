"""The direct method: the collocation transcription (:mod:`.collocation`), its IPOPT back end
(:mod:`.backend`), the multi-start search (:mod:`.search`) and its entry point
(:mod:`.planner`)."""

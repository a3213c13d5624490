"""What is planned: the vehicle (:mod:`.vehicle`), the water it moves in (:mod:`.current`) and
the problem (:mod:`.problem`: start, goal, horizon, obstacles, limits). No solver is imported
here."""

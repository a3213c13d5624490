"""Ocean forecasts: CF-NetCDF files read (:mod:`.reader`), stored per API key (:mod:`.store`),
and turned into a plan's gridded current and land (:mod:`.field`, :mod:`.land`)."""

"""Names shared by run_one and the suite runner (kept free of torch imports)."""

TRAINED_MARKER = ".trained"  # created in the work folder when the timed part of a run is over

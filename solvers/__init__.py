"""Numerical core: problem definition, motion laws, transcription and solver back end."""

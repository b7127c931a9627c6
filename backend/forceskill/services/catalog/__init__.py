"""The catalog: cohorts, subjects, trials and their incisions, and their export and import."""

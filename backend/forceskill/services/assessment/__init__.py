"""Assessment: fitting trials against the reference, analytics, ratings, reports and references."""

"""Data governance (docs/governance.md): the site's retention policy applied by the sweep job,
legal holds per subject, and the erasure of a subject everywhere."""

"""Proficiency-based progression: trainees' outcomes, sequential tests and learning curves."""

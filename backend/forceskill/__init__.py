"""forceskill: surgical cutting skill from scalpel force (thesis: Straizys, 'Learning human-like
skills for cutting soft objects using force sensing')."""

__version__ = "0.1.0"

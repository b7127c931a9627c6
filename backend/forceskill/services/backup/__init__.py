"""Backup and restore of a site: its database (and, where a site has one, its media folder) in
one archive that `forceskill backup` writes and `forceskill restore` reads."""

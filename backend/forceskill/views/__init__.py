"""Plotly figure builders: plain arrays and dicts in, figure JSON (dicts) out; no database.

``trial`` draws one trial's report, ``subject`` a subject's learning curve, ``cohort`` the
instructor's cohort view (thesis Figs. 5.8 and 5.13). ``style`` holds the Okabe-Ito palette and
the shared layout; ``reading`` turns a fitted model into plain sentences.
"""

"""The study report: ``index.html`` with its figures and one tidy CSV per table.

``html`` writes the page and the tables, ``figures`` the matplotlib figures. May import
everything of ``analysis`` below it.
"""

"""The experiment leader's console: prompts, answers, live status lines.

``terminal`` is the line-based console with injectable input. May import
``study.store``, ``protocol`` and ``exceptions``.
"""

"""Study protocols and what follows from them before anyone drives.

The TOML format and its validating loader (``definition``, docs/protocol-format.md, with
``_checks`` and ``_toml_lines`` for one-line errors), the randomization schemes
(``randomize``), a participant's session plan (``plan``) and the inclusion rules of the
analysis (``exclusion``). May import ``study.exceptions``, ``ratings`` and ``protocols``.
"""

"""The study folder and study.db: what is stored, and every state change as a transaction.

The folder's files (``layout``, ``files``), the SQLite connection and transactions
(``database``, ``migrations``), the state machines (``states``), the rows and their read-only
records (``_rows``, ``records``), participant ids and demographics (``participants``) and the
open study (``folder``). May import ``study.protocol``, ``exceptions`` and ``ratings``.
"""

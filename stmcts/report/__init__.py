"""``stmcts plot``: figures and tables from run folders.

It reads files only (``manifest.json``, ``.hydra/config.yaml`` with ``yaml.safe_load``, and the
parquet tables), never imports the planners and never unpickles. Modules: :mod:`load` (finding
and grouping runs), :mod:`stats` (scores, bootstrap CIs, paired tests, the summary table),
:mod:`figures`, :mod:`animate`, :mod:`style` (labels and colours), :mod:`plot` (the command).
"""

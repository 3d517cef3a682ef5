"""The paper's evaluation (§7) as re-runnable experiments.

* :mod:`.configs` — Table 1 as data, the baselines grid, and their mapping to scenarios;
* :mod:`.plan` — the runs of an experiment (config × density × seed) and the scenario TOML;
* :mod:`.execute` — running them (parallel subprocesses, resume, failures recorded);
* :mod:`.stats` — means with t intervals and the seeded paired bootstrap;
* :mod:`.report` — ``runs.csv``, ``summary.json``; :mod:`.figures` — the PNGs;
* :mod:`.compare` — ``paper_comparison.md`` and the baselines' ``comparison.md``.
"""

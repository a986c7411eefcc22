"""Sweeps: many scenarios × algorithms × settings × seeds, one training task each.

The pieces, each written once and shared by both engines:

- :mod:`mavferry.sweep.tasks`: the algorithm registry and the task function run
  in a worker (the only algorithm-specific code);
- :mod:`mavferry.sweep.grid`: ``--seeds`` and ``--set`` parsing, type-checked against
  the algorithm's config dataclass, and the task grid with stable ids;
- :mod:`mavferry.sweep.engines`: one :class:`~mavferry.sweep.engines.Engine`
  interface, a process pool (``local``) and Ray tasks (``ray``);
- :mod:`mavferry.sweep.store`: per-task result files written atomically, ``results.jsonl``,
  resume;
- :mod:`mavferry.sweep.runner`: the loop that feeds an engine and records what comes back;
- :mod:`mavferry.sweep.summary`: mean ± std over seeds, route frequencies, best setting, PNG.
"""

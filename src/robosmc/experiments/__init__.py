"""The experiments: what robosmc concludes about the paper, as data plus thin code.

- :mod:`~robosmc.experiments.paper`, :mod:`~robosmc.experiments.paper_run` and
  :mod:`~robosmc.experiments.paper_report`: the paper's experiment (``robosmc paper``);
- :mod:`~robosmc.experiments.hardware`: whether its verdict survives real hardware
  (``robosmc hardware``), two studies run by the generic machinery of :mod:`robosmc.studies`;
- :mod:`~robosmc.experiments.claims`: the claims both judge, one record and its verdict;
- :mod:`~robosmc.experiments.single`: one scenario file's run (``robosmc run``).

The layer sits above :mod:`robosmc.studies`, which imports nothing from it.
"""

"""``opws demo``: the paper's line driven closed loop on the simulated board, end to end.

- :mod:`tools.demo.board` starts ``opws serve`` in a subprocess and talks to its side channels;
- :mod:`tools.demo.drive` runs the line with the paper's tracker on the board's own poses;
- :mod:`tools.demo.report` writes ``trajectory.png``, ``truth.tum``, ``estimate.tum``,
  ``report.md`` and the summary printed at the end.
"""
